"""``python -m course.grade``: see ``course/grade/grade.py``."""

import sys

from course.grade import grade

sys.exit(grade.main())
