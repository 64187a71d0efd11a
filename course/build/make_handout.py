"""Build the student handout from the solved repository.

    python -m course.make_handout [--out dist]

Writes ``dist/handout/`` and ``dist/handout.zip`` (whose files sit under ``handout/``): every file
of the assignment (``project_files``) with each solution region replaced by its TODO prompt and a
``raise NotImplementedError`` (``markers``), instructor-only Markdown left out and
``pyproject.toml``'s pytest ``testpaths`` cut to the test folders that ship. Every file is
transformed in memory first, so a marker error, or a handout line that repeats a line of a
solution region (``solution_leaks``), stops the build with ``file:line: message`` and exit
status 1 before anything is written; the result is then written to a temporary folder and
moved into place.
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

from course.build.markers import END_PROMPT, MarkerError, MarkerErrors, find_regions, handout_text
from course.build.project_files import project_files, untracked_files

REPO = Path(__file__).resolve().parents[2]
ZIP_TIME = (2020, 1, 1, 0, 0, 0)  # a fixed timestamp, so the same sources give the same zip
TEXT_SUFFIXES = (".py", ".md")
# A solution line shorter than this once its whitespace is gone is an idiom that given code uses
# too ("withtorch.no_grad():", "ifterminatedortruncated:"), not a piece of the answer.
MIN_LEAK_CHARS = 30


def handout_files(root: Path = REPO) -> dict[str, tuple[bytes, int]]:
    """Relative path -> (content, file mode) of every handout file; raises ``MarkerErrors``."""
    files: dict[str, tuple[bytes, int]] = {}
    errors = []
    for name in project_files(root):
        path = root / name
        data = path.read_bytes()
        if name.endswith(TEXT_SUFFIXES):
            try:
                # newline="" semantics: decoding bytes keeps "\r\n", so unchanged lines stay
                # byte for byte what they were.
                data = handout_text(data.decode("utf-8"), name).encode("utf-8")
            except MarkerErrors as problem:
                errors.extend(problem.errors)
                continue
        files[name] = (data, path.stat().st_mode & 0o777)
    if "pyproject.toml" in files:
        data, mode = files["pyproject.toml"]
        files["pyproject.toml"] = (shipped_testpaths(data.decode("utf-8"), set(files))
                                   .encode("utf-8"), mode)
    if not errors:
        errors = solution_leaks(root, files)
    if errors:
        raise MarkerErrors(errors)
    return files


def shipped_testpaths(pyproject: str, names: set[str]) -> str:
    """``pyproject`` with pytest's ``testpaths`` cut to the folders that hold a handout file, so
    the handout names no folder (``research/tests``) that it does not have."""
    lines = pyproject.splitlines(keepends=True)
    for number, line in enumerate(lines):
        match = re.fullmatch(r'testpaths = \[(.*)\]\s*', line)
        if match:
            folders = re.findall(r'"([^"]+)"', match.group(1))
            kept = [f for f in folders if any(n.startswith(f"{f}/") for n in names)]
            lines[number] = "testpaths = [" + ", ".join(f'"{f}"' for f in kept) + "]\n"
    return "".join(lines)


def _normalised(line: str) -> str:
    return "".join(line.split())


def solution_leaks(root: Path, files: dict[str, tuple[bytes, int]]) -> list[MarkerError]:
    """Every line of the handout that repeats a line of a solution region.

    A solution line counts when it is code (not a comment), at least ``MIN_LEAK_CHARS`` long
    without its whitespace, and absent from the handout's own version of its file (so the given
    code it shares with the solution is not flagged). Lines are compared without whitespace, so
    re-indenting a copy of the answer, or quoting it in Markdown, is still found.
    """
    secrets: dict[str, str] = {}  # normalised line -> "file:line" of the solution it comes from
    for name, (data, _) in files.items():
        if not name.endswith(".py"):
            continue
        source = (root / name).read_text(encoding="utf-8")
        lines = source.splitlines()
        handout_lines = {_normalised(line) for line in data.decode("utf-8").splitlines()}
        for region in find_regions(source, name):
            code_start = next(i for i in range(region.begin, region.end)
                              if lines[i].strip() == END_PROMPT) + 1
            for index in range(code_start, region.end):
                code = _normalised(lines[index])
                if (len(code) >= MIN_LEAK_CHARS and not code.startswith("#")
                        and code not in handout_lines):
                    secrets.setdefault(code, f"{name}:{index + 1}")
    leaks = []
    for name, (data, _) in sorted(files.items()):
        if not name.endswith(TEXT_SUFFIXES):
            continue
        for number, line in enumerate(data.decode("utf-8").splitlines(), start=1):
            origin = secrets.get(_normalised(line))
            if origin is not None:
                leaks.append(MarkerError(name, number, f"repeats solution line {origin} "
                                                       f"({line.strip()!r}); the handout would "
                                                       "give the answer away"))
    return leaks


def write_folder(files: dict[str, tuple[bytes, int]], folder: Path) -> None:
    for name, (data, mode) in files.items():
        target = folder / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
        target.chmod(mode)


def write_zip(files: dict[str, tuple[bytes, int]], zip_path: Path, prefix: str) -> None:
    with zipfile.ZipFile(zip_path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name in sorted(files):
            data, mode = files[name]
            info = zipfile.ZipInfo(f"{prefix}/{name}" if prefix else name, date_time=ZIP_TIME)
            info.external_attr = (0o100000 | mode) << 16  # a regular file with its permissions
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, data)


def build(out: Path, root: Path = REPO,
          extra: dict[str, tuple[bytes, int]] | None = None) -> tuple[Path, Path]:
    """Write ``out/handout/`` and ``out/handout.zip``, with the ``extra`` files (name ->
    (content, mode)) added; returns their paths."""
    files = handout_files(root)  # raises before anything is written
    files.update(extra or {})
    out.mkdir(parents=True, exist_ok=True)
    folder, zip_path = out / "handout", out / "handout.zip"
    with tempfile.TemporaryDirectory(dir=out, prefix=".handout-") as scratch:
        new_folder, new_zip = Path(scratch) / "handout", Path(scratch) / "handout.zip"
        write_folder(files, new_folder)
        write_zip(files, new_zip, "handout")
        if folder.exists():
            shutil.rmtree(folder)
        new_folder.rename(folder)
        new_zip.replace(zip_path)
    return folder, zip_path


def shipping_twin_notes(points_path: Path | None = None) -> list[str]:
    """One line per hidden graded test whose public twin ships in the handout: hiding a test in
    points.json hides its points, not the public test that checks the same rule."""
    from course.docs import listing
    from course.grade.graded_tests import build_suite, shipping_twins

    _, tests = build_suite()
    points = listing.load_points(points_path or listing.DEFAULT_POINTS)
    ships = shipping_twins([test for test in tests if test.name in points], points)
    return [f"note: {name} is hidden in points.json, but its public twin ships in the handout: "
            + ", ".join(twins) for name, twins in ships.items()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m course.make_handout",
                                     description="Build the student handout folder and zip.")
    parser.add_argument("--out", type=Path, default=REPO / "dist",
                        help="folder to write handout/ and handout.zip into")
    parser.add_argument("--root", type=Path, default=REPO,
                        help="the solved repository to build from")
    args = parser.parse_args(argv)
    try:
        folder, zip_path = build(args.out, args.root)
    except MarkerErrors as problem:
        for error in problem.errors:
            print(f"error: {error}", file=sys.stderr)
        print("handout not written", file=sys.stderr)
        return 1
    for name in untracked_files(args.root):
        print(f"warning: {name} is not tracked by git, so it is not in the handout",
              file=sys.stderr)
    for note in shipping_twin_notes():
        print(note)
    print(f"wrote {folder}/ ({sum(1 for p in folder.rglob('*') if p.is_file())} files) "
          f"and {zip_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
