"""``python -m course.generated_docs``, kept as the command's name: its code is
``course/docs/generated_docs.py``."""

import sys

from course.docs import generated_docs

if __name__ == "__main__":
    sys.exit(generated_docs.main())
