"""``python -m course.measure_grading``, kept as the command's name: its code is
``course/measure/measure_grading.py``."""

import sys

from course.measure import measure_grading

if __name__ == "__main__":
    sys.exit(measure_grading.main())
