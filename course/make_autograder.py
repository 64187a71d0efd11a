"""``python -m course.make_autograder``, kept as the command's name: its code is
``course/build/make_autograder.py``."""

import sys

from course.build import make_autograder

if __name__ == "__main__":
    sys.exit(make_autograder.main())
