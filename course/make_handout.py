"""``python -m course.make_handout``, kept as the command's name: its code is
``course/build/make_handout.py``."""

import sys

from course.build import make_handout

if __name__ == "__main__":
    sys.exit(make_handout.main())
