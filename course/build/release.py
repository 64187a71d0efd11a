"""Build a release: the student handout and the Gradescope autograder from one commit, stamped.

    python -m course.release [--out dist/release] [--allow-dirty]

Writes ``OUT/handout.zip`` (and the unpacked ``OUT/handout/``) and ``OUT/autograder.zip`` from the
same sources, so an edited prompt or test can never reach one and not the other. Both carry the
release's version: ``VERSION.txt`` in the handout, ``version.json`` at the autograder's root (the
grader copies it into every results.json and scores.csv, see ``course/build/version.py``). The
version is the commit and a SHA-256 of the content of both zips' files, e.g.
``3f2a9c1d0b-7e41c0a9d2``. A tree with uncommitted changes or untracked files is refused, since
its commit would not say what was built, unless ``--allow-dirty`` is given; the version then says
``dirty``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from course.build import make_autograder, make_handout
from course.build.markers import MarkerErrors
from course.build.version import VERSION_FILE as AUTOGRADER_VERSION_FILE  # the grader reads it
from course.docs import generated_docs, graded_tables, grading_summary, listing, nonsense, one_slip
from course.docs.generated_docs import replace_block

REPO = Path(__file__).resolve().parents[2]
VERSION_FILE = "VERSION.txt"  # in the handout


def _git(root: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=True,
                          timeout=60).stdout


def uncommitted_changes(root: Path) -> list[str]:
    """``git status`` lines of every change and untracked (not ignored) file; empty when clean."""
    return [line for line in _git(root, "status", "--porcelain").splitlines() if line]


def content_hash(*file_sets: dict[str, tuple[bytes, int]]) -> str:
    """SHA-256 over the names, modes and bytes of the files, in a fixed order."""
    digest = hashlib.sha256()
    for files in file_sets:
        for name in sorted(files):
            data, mode = files[name]
            digest.update(f"{name}\0{mode:o}\0{len(data)}\0".encode())
            digest.update(data)
    return digest.hexdigest()


def release_version(root: Path, handout: dict[str, tuple[bytes, int]],
                    autograder: dict[str, tuple[bytes, int]], dirty: bool) -> dict[str, Any]:
    commit = _git(root, "rev-parse", "HEAD").strip()
    content = content_hash(handout, autograder)
    label = f"{commit[:10]}-{content[:10]}" + ("-dirty" if dirty else "")
    return {"version": label, "commit": commit, "content_sha256": content, "dirty": dirty}


def stale_pages(root: Path) -> list[str]:
    """What is generated from the points file and the graded tests (the autograder's, in
    ``course/``) but no longer agrees with them: ``root``'s HOMEWORK.md grading table,
    course/HIDDEN_TESTS.md, and course/README.md's tables made by grading where the grader, the
    reference or their rows changed since (``course/docs/graded_tables.py``), each with the
    command that regenerates it."""
    stale = []
    homework = (root / "HOMEWORK.md").read_text(encoding="utf-8")
    if replace_block(homework, "grading", grading_summary.current_table()) != homework:
        stale.append("HOMEWORK.md's grading table (run python -m course.grading_summary)")
    stale += generated_docs.stale_blocks(root)
    if not listing.page_is_current():
        stale.append("course/HIDDEN_TESTS.md (run python -m course.listing --write)")
    stale += [problem for table in (one_slip.TABLE, nonsense.TABLE)
              if (problem := graded_tables.staleness(table, root))]
    return stale


def build(out: Path, root: Path = REPO, allow_dirty: bool = False) -> dict[str, Any]:
    """Write the release into ``out``; returns the version. Raises ``ValueError`` for a dirty
    tree (unless allowed) or a generated page that is out of date, and ``MarkerErrors`` for a
    handout that cannot be built."""
    changes = uncommitted_changes(root)
    if changes and not allow_dirty:
        raise ValueError(f"the tree has {len(changes)} uncommitted change(s) or untracked "
                         f"file(s), e.g. {changes[0].strip()!r}: commit them, or pass "
                         "--allow-dirty")
    stale = stale_pages(root)
    if stale:
        raise ValueError("out of date with course/points.json or the graded tests: "
                         + "; ".join(stale))
    handout = make_handout.handout_files(root)
    autograder = make_autograder.autograder_files(root)
    version = release_version(root, handout, autograder, dirty=bool(changes))

    stamp = (f"{version['version']}\n"
             "The version of this handout; name it when you report a problem.\n").encode()
    make_handout.build(out, root, extra={VERSION_FILE: (stamp, 0o644)})
    version_json = (json.dumps(version, indent=2) + "\n").encode()
    make_autograder.build(out / "autograder.zip", root,
                          extra={AUTOGRADER_VERSION_FILE: (version_json, 0o644)})
    (out / "release.json").write_text(json.dumps(version, indent=2) + "\n", encoding="utf-8")
    return version


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m course.release",
                                     description="Build the handout and the autograder from one "
                                                 "commit, stamped with its version.")
    parser.add_argument("--out", type=Path, default=REPO / "dist" / "release",
                        help="folder to write handout.zip, handout/ and autograder.zip into")
    parser.add_argument("--allow-dirty", action="store_true",
                        help="build from uncommitted changes (the version says 'dirty')")
    args = parser.parse_args(argv)
    try:
        version = build(args.out, REPO, args.allow_dirty)
    except (ValueError, subprocess.CalledProcessError) as problem:
        print(f"python -m course.release: error: {problem}", file=sys.stderr)
        return 1
    except MarkerErrors as problem:
        for error in problem.errors:
            print(f"error: {error}", file=sys.stderr)
        print("release not written", file=sys.stderr)
        return 1
    for note in make_handout.shipping_twin_notes():
        print(note)
    print(f"release {version['version']}: wrote {args.out}/handout.zip and "
          f"{args.out}/autograder.zip")
    return 0


if __name__ == "__main__":
    sys.exit(main())
