"""``python -m course.gradescope_limits``, kept as the command's name: its code is
``course/measure/gradescope_limits.py``."""

import sys

from course.measure import gradescope_limits

if __name__ == "__main__":
    sys.exit(gradescope_limits.main())
