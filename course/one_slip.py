"""``python -m course.one_slip``, kept as the command's name: its code is
``course/docs/one_slip.py``."""

import sys

from course.docs import one_slip

if __name__ == "__main__":
    sys.exit(one_slip.main())
