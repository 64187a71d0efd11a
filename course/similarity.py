"""``python -m course.similarity``, kept as the command's name: its code is
``course/term/similarity.py``."""

import sys

from course.term import similarity

if __name__ == "__main__":
    sys.exit(similarity.main())
