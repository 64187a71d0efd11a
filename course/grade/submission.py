"""Find the student's ``trainer.py`` and ``run_episode.py`` in a zip or a folder.

Students zip what they like: the two files alone, the whole handout folder, a folder inside the
zip, a ``__MACOSX`` copy of everything; a folder whose only source is one zip (a zip uploaded
as a file) is graded from that zip. Only files named exactly ``trainer.py`` and
``run_episode.py`` count; where there are several, the shallowest wins (then the first in
alphabetical order) and a note says which. Nothing is extracted: the chosen files are read
straight from the zip, so paths inside it cannot point anywhere else.
"""

from __future__ import annotations

import codecs
import io
import os
import stat
import tokenize
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from run_records import STUDENT_FILES  # the files students edit, for runs and grading alike

MAX_FILE_BYTES = 1_000_000
IGNORED_FOLDERS = {"__MACOSX", "__pycache__", ".git", ".venv", "venv", "node_modules"}


@dataclass
class Submission:
    files: dict[str, bytes] = field(default_factory=dict)  # name -> content, for those found
    chosen: dict[str, str] = field(default_factory=dict)  # name -> its path in the submission
    notes: list[str] = field(default_factory=list)  # messages for the student
    problem: str | None = None  # the submission could not be read at all


def _ignored(parts: tuple[str, ...]) -> bool:
    return any(part in IGNORED_FOLDERS or part.startswith(".") for part in parts[:-1])


def _pick(candidates: list[str], name: str, submission: Submission) -> str | None:
    if not candidates:
        submission.notes.append(f"{name} was not found in the submission; it is graded as the "
                                "handout's unfinished starter")
        return None
    candidates.sort(key=lambda path: (len(PurePosixPath(path).parts), path))
    if len(candidates) > 1:
        submission.notes.append(f"found {len(candidates)} files named {name} "
                                f"({', '.join(candidates)}); graded the shallowest, "
                                f"{candidates[0]}")
    return candidates[0]


def _from_zip(path: Path, submission: Submission) -> None:
    try:
        archive = zipfile.ZipFile(path)
    except Exception as error:  # BadZipFile, OSError, or whatever else a broken zip raises
        submission.problem = f"the zip could not be opened: {error}"
        return
    with archive:
        members = {}
        for info in archive.infolist():
            mode = info.external_attr >> 16
            if info.is_dir() or stat.S_ISLNK(mode):
                continue
            parts = PurePosixPath(info.filename.replace("\\", "/")).parts
            if parts and parts[-1] in STUDENT_FILES and not _ignored(parts):
                members["/".join(parts)] = info
        for name in STUDENT_FILES:
            chosen = _pick([p for p in members if PurePosixPath(p).name == name], name,
                           submission)
            if chosen is None:
                continue
            info = members[chosen]
            if info.file_size > MAX_FILE_BYTES:
                submission.notes.append(f"{chosen} is {info.file_size} bytes, over the "
                                        f"{MAX_FILE_BYTES}-byte limit; it was not graded")
                continue
            try:
                submission.files[name] = archive.read(info)[:MAX_FILE_BYTES + 1]
            except Exception as error:  # a bad CRC, zlib.error (a corrupt stream), encrypted
                submission.notes.append(f"{chosen} could not be read from the zip: {error}")
                continue
            submission.chosen[name] = chosen


def _from_folder(path: Path, submission: Submission) -> None:
    found: list[str] = []
    for folder, subfolders, files in os.walk(path):  # does not follow symbolic links
        relative = Path(folder).relative_to(path).parts
        subfolders[:] = sorted(name for name in subfolders
                               if not _ignored((*relative, name, "")))
        for name in files:
            if name in STUDENT_FILES and not (Path(folder) / name).is_symlink():
                found.append("/".join((*relative, name)))
    for name in STUDENT_FILES:
        chosen = _pick([p for p in found if PurePosixPath(p).name == name], name, submission)
        if chosen is None:
            continue
        file_path = path / chosen
        if file_path.stat().st_size > MAX_FILE_BYTES:
            submission.notes.append(f"{chosen} is over the {MAX_FILE_BYTES}-byte limit; it was "
                                    "not graded")
            continue
        submission.files[name] = file_path.read_bytes()
        submission.chosen[name] = chosen


def _zips_alone_in(folder: Path) -> list[Path]:
    """The zips at the top of ``folder``, where no file of its tree is a student file."""
    for _, _, files in os.walk(folder):
        if any(name in STUDENT_FILES for name in files):
            return []
    return sorted(entry for entry in folder.iterdir() if entry.suffix.lower() == ".zip"
                  and not entry.is_symlink() and entry.is_file() and zipfile.is_zipfile(entry))


def source_problem(name: str, data: bytes) -> str | None:
    """Why a submitted file is not graded, or None: Python must read it as the UTF-8 text that
    the diffs show. A PEP 263 coding comment naming another encoding (utf-7 can hide code in
    what reads as a comment) or bytes that are not UTF-8 mean no grade."""
    try:
        declared, _ = tokenize.detect_encoding(io.BytesIO(data).readline)
    except SyntaxError as error:  # an unknown encoding, or a first line that is not UTF-8
        return f"{name} cannot be read as Python source ({error}); save it as UTF-8: not graded"
    if codecs.lookup(declared).name not in ("utf-8", "utf-8-sig"):
        return (f"{name} declares the encoding {declared!r} in a coding comment on its first "
                "two lines; the grader accepts only UTF-8 source (remove the comment or make it "
                "utf-8): not graded")
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as error:
        return (f"{name} is not valid UTF-8 (byte {data[error.start]:#04x} at offset "
                f"{error.start}); save it as UTF-8: not graded")
    return None


def find_submission(path: Path) -> Submission:
    """The student's two files in ``path`` (a zip or a folder), with notes on what was chosen."""
    submission = Submission()
    if path.is_dir():
        zips = _zips_alone_in(path)
        if len(zips) == 1:  # a zip uploaded inside the submission: grade what it holds
            submission.notes.append(f"graded the files in {zips[0].name}, the one zip in the "
                                    "submission")
            _from_zip(zips[0], submission)
        else:
            _from_folder(path, submission)
    elif path.is_file() and zipfile.is_zipfile(path):
        _from_zip(path, submission)
    elif path.exists():
        submission.problem = f"{path.name} is neither a zip nor a folder"
    else:
        submission.problem = f"{path} does not exist"
    for name, data in submission.files.items():
        submission.problem = submission.problem or source_problem(name, data)
    return submission
