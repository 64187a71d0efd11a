"""A similarity check of a term's submissions, for staff: which pairs share code beyond the starter.

    python -m course.similarity dist/grades [--out REPORT.md] [--threshold 0.5]

Reads the files a batch left in ``OUT/diffs/<student>/`` (``trainer.py``, ``run_episode.py``, as
graded) and the starters in ``OUT/diffs/_starter/`` (``course/term/term.py``), compares every
pair of submissions, file by file, with copydetect (https://github.com/blingenf/copydetect), and
writes a ranked report: Markdown (``OUT/similarity.md`` unless ``--out``; the pairs at or above
``--threshold``) and CSV beside it (every pair). Nothing leaves the machine.

copydetect tokenizes the code (Pygments), replaces the names of variables, attributes, functions
and classes by one letter each and every string by another, drops comments and whitespace, and
fingerprints each run of ``NOISE_THRESHOLD`` characters of what is left. Every fingerprint that
also occurs in a starter is boilerplate and removed, so the given code counts for nothing. A
file's own code is what remains; two files share what fingerprints they have in common. Every
fingerprint is kept (no winnowing), so the scores do not depend on Python's per-process string
hashing.

A pair's score for one file is the fraction of the two files' own code found in the other:
(A's code found in B + B's code found in A) / (A's code + B's code); 1.0 for a verbatim copy, 0
when neither has code of its own. "combined" is the same over both files.
"""

from __future__ import annotations

import argparse
import io
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from course.grade.report import write_csv as write_table
from course.grade.submission import STUDENT_FILES
from course.term.term import DIFFS, SIMILARITY_REPORT, STARTER_FOLDER

NOISE_THRESHOLD = 25  # copydetect's default: a shared run shorter than this is not a match
DEFAULT_THRESHOLD = 0.5
REPORT_NAME = SIMILARITY_REPORT
CSV_COLUMNS = ("rank", "student_a", "student_b", "combined", *STUDENT_FILES, "a_in_b", "b_in_a")
LIMITS = """\
What this check cannot catch, and what its scores mean:

- **Rewritten code.** A match needs a run of {k} characters of tokens in the same order. Renamed
  variables, changed comments, strings and spacing do not hide a copy, but reordered statements,
  another loop or call style, inlined or split expressions, or a statement inserted every few
  lines do.
- **Copies from outside this batch.** Only these submissions are compared with each other: a
  solution from a previous term, the web or an AI assistant shows only where two students used
  the same one.
- **Code the starter also has.** Every run that also occurs in the handout's starter (its given
  code and prompts) is removed: a copied fill made of the given code's own phrases scores low.
- **Short fills.** Each TODO region needs a few lines; everyone fills the same regions from the
  same prompts, and names are reduced to one letter, so independent correct fills share runs
  too. A high score is a reason to read both files side by side, not a finding.
"""


class SimilarityError(ValueError):
    """A problem with the folder or the command (one line, for the staff member who ran it)."""


@dataclass
class Pair:
    """How much of their own code two submissions share."""

    a: str
    b: str
    per_file: dict[str, float | None]  # None: one of them has no such file
    combined: float
    a_in_b: float  # the fraction of A's own code (both files) found in B
    b_in_a: float


def read_submissions(out: Path) -> tuple[dict[str, str], dict[str, dict[str, str]]]:
    """(starter text per file, {student: {file: text}}) from ``out/diffs``."""
    diffs = out / DIFFS
    starter_folder = diffs / STARTER_FOLDER
    if not starter_folder.is_dir():
        raise SimilarityError(f"{out} has no {DIFFS}/{STARTER_FOLDER}/: give the --out folder "
                              "of python -m course.grade --batch")
    starters = {name: (starter_folder / name).read_text(encoding="utf-8")
                for name in STUDENT_FILES if (starter_folder / name).is_file()}
    submissions = {}
    for folder in sorted(diffs.iterdir()):
        if folder.is_dir() and folder.name != STARTER_FOLDER:
            # Submitted bytes, as graded: not necessarily UTF-8.
            submissions[folder.name] = {
                name: (folder / name).read_bytes().decode("utf-8", errors="replace")
                for name in STUDENT_FILES if (folder / name).is_file()}
    if len(submissions) < 2:
        raise SimilarityError(f"{diffs} holds {len(submissions)} submission(s): a similarity "
                              "check needs at least two")
    return starters, submissions


def compare(starters: dict[str, str], submissions: dict[str, dict[str, str]]) -> list[Pair]:
    """Every pair of submissions, most similar first."""
    try:
        import numpy as np
        from copydetect import CodeFingerprint, compare_files
    except ImportError as error:
        raise SimilarityError(f"the similarity check needs copydetect ({error}): "
                              "pip install -r course/requirements.txt") from error

    def fingerprint(text: str, name: str, boilerplate: Any = None) -> Any:
        # win_size=1 keeps every fingerprint; the file name picks Pygments' Python lexer.
        return CodeFingerprint(name, NOISE_THRESHOLD, 1, boilerplate, fp=io.StringIO(text))

    boilerplate = np.unique(np.array(
        [h for name, text in starters.items() for h in fingerprint(text, name).hashes],
        dtype=np.int64))
    prints = {student: {name: fingerprint(text, name, boilerplate)
                        for name, text in files.items()}
              for student, files in submissions.items()}
    students = sorted(prints)
    pairs = []
    for i, a in enumerate(students):
        for b in students[i + 1:]:
            per_file: dict[str, float | None] = {}
            own_a = own_b = found_a = found_b = 0.0
            for name in STUDENT_FILES:
                if name not in prints[a] or name not in prints[b]:
                    per_file[name] = None
                    continue
                first, second = prints[a][name], prints[b][name]
                _, (share_a, share_b), _ = compare_files(first, second)
                matched_a = share_a * first.token_coverage
                matched_b = share_b * second.token_coverage
                own = first.token_coverage + second.token_coverage
                per_file[name] = (matched_a + matched_b) / own if own else 0.0
                own_a += first.token_coverage
                own_b += second.token_coverage
                found_a += matched_a
                found_b += matched_b
            pairs.append(Pair(
                a, b, per_file,
                combined=(found_a + found_b) / (own_a + own_b) if own_a + own_b else 0.0,
                a_in_b=found_a / own_a if own_a else 0.0,
                b_in_a=found_b / own_b if own_b else 0.0))
    pairs.sort(key=lambda pair: (-pair.combined, pair.a, pair.b))
    return pairs


def _score(value: float | None) -> str:
    return "" if value is None else f"{value:.2f}"


def _row(rank: int, pair: Pair) -> list[str]:
    return [str(rank), pair.a, pair.b, _score(pair.combined),
            *(_score(pair.per_file[name]) for name in STUDENT_FILES),
            _score(pair.a_in_b), _score(pair.b_in_a)]


def write_csv(path: Path, pairs: list[Pair]) -> None:
    """Every pair, through the tools' one CSV writer (a student named ``=...`` runs nothing)."""
    write_table([dict(zip(CSV_COLUMNS, _row(rank, pair), strict=True))
                 for rank, pair in enumerate(pairs, 1)], path, CSV_COLUMNS)


def count(number: int, noun: str) -> str:
    """``1 pair``, ``3 pairs``."""
    return f"{number} {noun}" + ("" if number == 1 else "s")


def markdown(out: Path, pairs: list[Pair], students: int, threshold: float, csv_name: str) -> str:
    """The report: what was compared, what it cannot catch, the pairs at or above the threshold."""
    shown = [pair for pair in pairs if pair.combined >= threshold]
    lines = [
        f"# Similarity of the submissions in `{out}`",
        "",
        f"{count(students, 'submission')}, {count(len(pairs), 'pair')}, compared with "
        f"copydetect (noise threshold {NOISE_THRESHOLD}) with the starters in "
        f"`{DIFFS}/{STARTER_FOLDER}/` as boilerplate. "
        f"Scores run from 0 (no own code shared) to 1 (a verbatim copy); `a_in_b` is the "
        f"fraction of A's own code found in B. The {count(len(shown), 'pair')} with a combined "
        f"score of at least {threshold:g} are below, most similar first; `{csv_name}` has "
        "every pair.",
        "",
        LIMITS.format(k=NOISE_THRESHOLD),
    ]
    if not shown:
        lines.append(f"No pair reaches {threshold:g}.")
        return "\n".join(lines) + "\n"
    lines.append("| " + " | ".join(CSV_COLUMNS) + " |")
    lines.append("|" + "---|" * len(CSV_COLUMNS))
    lines.extend("| " + " | ".join(_row(rank, pair)) + " |"
                 for rank, pair in enumerate(shown, 1))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m course.similarity",
        description="Rank every pair of a batch's submissions by the code they share beyond "
                    "the starter (copydetect, offline).")
    parser.add_argument("grades", type=Path, metavar="GRADES_OUT",
                        help="the --out folder of python -m course.grade --batch")
    parser.add_argument("--out", type=Path, default=None,
                        help=f"the Markdown report (default GRADES_OUT/{REPORT_NAME}); the CSV "
                             "of every pair is written beside it, with the suffix .csv")
    parser.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD,
                        help="the lowest combined score the Markdown report lists "
                             f"(0 to 1, default {DEFAULT_THRESHOLD})")
    args = parser.parse_args(argv)
    if not 0 <= args.threshold <= 1:
        parser.error(f"--threshold must be between 0 and 1, not {args.threshold:g}")
    report = args.out or args.grades / REPORT_NAME
    table = report.with_suffix(".csv")
    try:
        if not args.grades.is_dir():
            raise SimilarityError(f"{args.grades}: no such folder")
        starters, submissions = read_submissions(args.grades)
        pairs = compare(starters, submissions)
        report.parent.mkdir(parents=True, exist_ok=True)
        write_csv(table, pairs)
        report.write_text(markdown(args.grades, pairs, len(submissions), args.threshold,
                                   table.name), encoding="utf-8")
    except (SimilarityError, OSError) as error:
        print(f"python -m course.similarity: error: {error}", file=sys.stderr)
        return 1
    top = f"; most similar: {pairs[0].a} and {pairs[0].b}, {pairs[0].combined:.2f}"
    print(f"compared {count(len(pairs), 'pair')} of {count(len(submissions), 'submission')}"
          f"{top}\nwrote {report} and {table}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
