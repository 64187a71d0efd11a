"""``python -m course.check_autograder``, kept as the command's name: its code is
``course/build/check_autograder.py``."""

import sys

from course.build import check_autograder

if __name__ == "__main__":
    sys.exit(check_autograder.main())
