"""``python -m course.nonsense``, kept as the command's name: its code is
``course/docs/nonsense.py``."""

import sys

from course.docs import nonsense

if __name__ == "__main__":
    sys.exit(nonsense.main())
