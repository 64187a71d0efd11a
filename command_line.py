"""What the scripts share on the command line: one-line errors and the checked argument types.

A bad flag is answered with one line on stderr and exit status 2, never a traceback or the whole
usage text, by every script (``main.py``, ``experiments.py``, ``check_results.py``, ...).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import NoReturn


class OneLineErrorParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (argparse adds the usage too)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def fail(prog: str, message: str) -> NoReturn:
    """Print ``prog: error: message`` on stderr and exit with status 2."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def integer_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer that is at least ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


def float_in(low: float, high: float, *, low_inclusive: bool,
             high_inclusive: bool) -> Callable[[str], float]:
    """An argparse type: a number in the interval from ``low`` to ``high``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        above = value >= low if low_inclusive else value > low
        below = value <= high if high_inclusive else value < high
        if not (above and below):
            left, right = "[" if low_inclusive else "(", "]" if high_inclusive else ")"
            interval = f"{left}{low:g}, {high:g}{right}"
            raise argparse.ArgumentTypeError(f"must be in {interval}, got {text}")
        return value

    return parse
