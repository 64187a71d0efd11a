"""``python -m course.term``: see ``course/term/term.py``."""

import sys

from course.term import term

sys.exit(term.main())
