"""``python -m course.listing``, kept as the command's name: its code is
``course/docs/listing.py``."""

import sys

from course.docs import listing

if __name__ == "__main__":
    sys.exit(listing.main())
