"""``python -m course.grading_summary``, kept as the command's name: its code is
``course/docs/grading_summary.py``."""

import sys

from course.docs import grading_summary

if __name__ == "__main__":
    sys.exit(grading_summary.main())
