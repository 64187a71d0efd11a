"""``python -m course.gradescope_replica``, kept as the command's name: its code is
``course/measure/gradescope_replica.py``."""

import sys

from course.measure import gradescope_replica

if __name__ == "__main__":
    sys.exit(gradescope_replica.main())
