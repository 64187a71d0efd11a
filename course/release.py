"""``python -m course.release``, kept as the command's name: its code is
``course/build/release.py``."""

import sys

from course.build import release

if __name__ == "__main__":
    sys.exit(release.main())
