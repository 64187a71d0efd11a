"""The generated blocks of the Markdown pages, and README.md's table of the flags.

    python -m course.generated_docs            # rewrite README.md's flags table from config.py
    python -m course.generated_docs --check    # exit 1 if it is out of date

A generated block is the lines between the whole lines ``<!-- BEGIN GENERATED <name> -->`` and
``<!-- END GENERATED <name> -->``. Each block has one writer, which reads the block's facts from
where they live: ``flags`` (README.md) here from ``config.TrainConfig``, ``grading``
(HOMEWORK.md) in ``course/docs/grading_summary.py`` from ``course/points.json``,
``expected_results`` (README.md, HOMEWORK.md) in ``research/make_bands.py`` from
``expected_results.json``, and ``one-slip`` (course/README.md) in ``course/docs/one_slip.py``.
``course.build.release`` refuses to build while a block is out of date.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"


def markers(name: str) -> tuple[str, str]:
    return f"<!-- BEGIN GENERATED {name} -->", f"<!-- END GENERATED {name} -->"


def _bounds(text: str, name: str) -> tuple[list[str], int, int]:
    begin, end = markers(name)
    lines = text.split("\n")
    if lines.count(begin) != 1 or lines.count(end) != 1 or lines.index(begin) > lines.index(end):
        raise ValueError(f"needs exactly one pair of whole lines {begin} and {end}")
    return lines, lines.index(begin), lines.index(end)


def read_block(text: str, name: str) -> str:
    """The lines of the block ``name`` of ``text``; ``ValueError`` without its markers."""
    lines, begin, end = _bounds(text, name)
    return "\n".join(lines[begin + 1:end])


def replace_block(text: str, name: str, block: str) -> str:
    """``text`` with the block ``name`` replaced by ``block``; ``ValueError`` without its
    markers."""
    lines, begin, end = _bounds(text, name)
    return "\n".join([*lines[:begin + 1], block, *lines[end:]])


def flags_table(root: Path = REPO) -> str:
    """README.md's flags table, from the ``config.py`` of ``root``."""
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    import config

    return config.flags_table()


def stale_blocks(root: Path = REPO) -> list[str]:
    """The blocks written here that no longer agree with their source, with their command."""
    readme = (root / "README.md").read_text(encoding="utf-8")
    if read_block(readme, "flags") != flags_table(root):
        return ["README.md's flags table (run python -m course.generated_docs)"]
    return []


def write_or_check(path: Path, name: str, block: str, *, check: bool, what: str,
                   command: str, source: str) -> int:
    """Write ``block`` into the block ``name`` of the page ``path`` (or, with ``check``, only
    say whether it is there already); prints one line and returns the exit status."""
    text = path.read_text(encoding="utf-8")
    try:
        updated = replace_block(text, name, block)
    except ValueError as problem:
        print(f"{command}: error: {path.name} {problem}", file=sys.stderr)
        return 1
    if check:
        if updated != text:
            print(f"{path.name}'s {what} is out of date: run {command}", file=sys.stderr)
            return 1
        print(f"{path.name}'s {what} agrees with {source}")
        return 0
    path.write_text(updated, encoding="utf-8")
    print(f"wrote the {what} into {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m course.generated_docs",
                                     description="Write README.md's flags table from config.py.")
    parser.add_argument("--check", action="store_true",
                        help="only check that the table is up to date")
    args = parser.parse_args(argv)
    return write_or_check(README, "flags", flags_table(), check=args.check, what="flags table",
                          command="python -m course.generated_docs", source="config.py")


if __name__ == "__main__":
    sys.exit(main())
