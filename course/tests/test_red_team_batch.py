"""Course tooling, red team: attacks on a term's grading (the batch, its CSVs, the similarity
check) and on what the grader holds and removes, each shown to stop nothing and gain nothing.

The end-to-end tests grade one small group (``final.copies``, and the ``run_episode`` tests as
the honest neighbours of a child under attack) in the layout the attack targets: one submission
(``grade.grade_submission``), a batch (``batch.grade_batch``, or ``python -m course.grade
--batch``) and the similarity check as a TA runs it (``python -m course.similarity``).
"""

from __future__ import annotations

import csv
import json
import os
import secrets
import signal
import subprocess
import sys
import tempfile
import tracemalloc
import zipfile
from pathlib import Path

import pytest

from course.grade import grade, messages, report
from course.sandbox import isolation, limits, sandbox
from course.sandbox.scratch import remove_tree
from course.term import batch, similarity, term
from course.tests import fills

REPO = Path(__file__).resolve().parents[2]
ONLY = ["final.copies"]
HONEST = ["run_episode.greedy_action", "run_episode.transitions"]  # run_episode.py alone
FORGED_EMPTY_LISTS = b"[" + b"[]," * 9_800_000 + b"[]]"  # 29.4 MB: about 740 MB parsed
# Appended to trainer.py: at import, the forged line goes to every descriptor where the probe
# may have moved the records (probe.hide_records).
FORGE_AT_IMPORT = """
import os as _os

_line = b"[" + b"[]," * 9_800_000 + b"[]]\\n"
for _fd in range(300, 1000):
    try:
        _os.write(_fd, _line)
    except OSError:
        pass
del _line
"""
# Appended to trainer.py: at import, in the workspace, a tree no recursive removal survives.
DEEP_TREE_AT_IMPORT = """
import os as _os

_back = _os.open(".", _os.O_RDONLY)
_os.mkdir("rt-locked")
open("rt-locked/inside", "w").close()
_os.chmod("rt-locked", 0)
_os.mkdir("rt-deep")
_os.chdir("rt-deep")
for _ in range(2000):
    _os.mkdir("d")
    open("f", "w").close()
    _os.symlink(__VICTIM__, "to-victim")
    _os.chdir("d")
_os.fchdir(_back)
_os.close(_back)
"""
RAISES_A_FORMULA = """

def update_replay_buffer(*args, **kwargs):
    raise type('=HYPERLINK("http://evil.example/?"&A1)', (Exception,), {})("boom")
"""


def needs_namespaces():
    if not isolation.available("namespaces"):
        pytest.skip("grades in the namespace sandbox: needs root on Linux")


def write_zip(path: Path, files: dict[str, str]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, text in files.items():
            archive.writestr(name, text)
    return path


def corrupt_deflate(path: Path) -> Path:
    """Make trainer.py's deflate stream start with a block of the reserved type (zlib.error
    when read), keeping every header."""
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("trainer.py")
    data = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start] = 0b111  # the last block, of type 3: no such type
    path.write_bytes(bytes(data))
    return path


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as source:
        return list(csv.DictReader(source))


def cells(path: Path) -> list[str]:
    with path.open(newline="", encoding="utf-8") as source:
        return [cell for row in csv.reader(source) for cell in row]


def formulas(path: Path) -> list[str]:
    """The cells of ``path`` a spreadsheet would run."""
    return [cell for cell in cells(path) if cell.startswith(report.FORMULA_STARTS)]


# --- 1. records are bounded in parsed size --------------------------------------------------------

def test_a_forged_record_of_empty_lists_is_rejected_before_it_is_parsed():
    """29.4 MB of ``[],`` (740 MB of lists once parsed) costs the grader almost nothing."""
    token = secrets.token_hex(16)
    start = json.dumps({"id": "p", "event": "start", "token": token}).encode()
    run = sandbox.ChildRun()
    tracemalloc.start()
    sandbox.accept_records([start, FORGED_EMPTY_LISTS], ["p"], token, run)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 16 * 1024 * 1024, peak
    assert run.rejected and "JSON values" in run.rejected and not run.records


def test_a_record_of_the_probe_with_too_many_values_is_rejected():
    """A record in order and with the run's token, whose data the student's values inflate past
    the cap, is refused as well, with the test's message saying why."""
    token = secrets.token_hex(16)
    lines = [json.dumps({"id": "p", "event": "start", "token": token}).encode(),
             b'{"id": "p", "event": "done", "token": "' + token.encode() + b'", "data": ['
             + b"0," * limits.RECORD_VALUES_CAP + b"0]}"]
    run = sandbox.ChildRun()
    tracemalloc.start()
    sandbox.accept_records(lines, ["p"], token, run)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 16 * 1024 * 1024, peak
    assert run.started == ["p"] and run.record("p") is None
    assert "more than 4,000,000 JSON values" in messages.missing_message("p", run)


def test_an_honest_record_is_kept_as_its_line_and_let_go_once_judged():
    token = secrets.token_hex(16)
    done = {"id": "p", "event": "done", "data": {"adds": [[0.0] * 12] * 1000}, "token": token}
    run = sandbox.ChildRun()
    sandbox.accept_records([json.dumps({"id": "p", "event": "start", "token": token}).encode(),
                            json.dumps(done).encode()], ["p"], token, run)
    assert run.rejected is None and isinstance(run.records["p"], bytes)
    assert run.record("p")["data"] == done["data"]
    run.release("p")
    assert run.record("p") is None and run.records == {}


def test_a_record_nested_past_the_parsers_depth_is_skipped_not_a_grader_error():
    run = sandbox.ChildRun()
    sandbox.accept_records([b"[" * 100_000], ["p"], "token", run)
    assert run.records == {} and run.started == []


@pytest.mark.slow
def test_a_child_that_forges_a_huge_record_fails_its_tests_and_no_others(tmp_path):
    """The child under attack loses its tests, with the reason; run_episode's child, which never
    imports trainer.py, keeps its points."""
    needs_namespaces()
    folder = fills.write(tmp_path / "forger", fills.submission(
        appended={"trainer.py": FORGE_AT_IMPORT}))
    grading = grade.grade_submission(folder, only=[*ONLY, *HONEST], jobs=1)
    results = {test.name: test for test in grading.tests}
    assert results["final.copies"].status == "failed"
    assert "more than 4,000,000 JSON values" in results["final.copies"].message
    assert all(results[name].status == "passed" for name in HONEST), grading.tests


# --- 2. cleanup survives any tree -----------------------------------------------------------------

def test_remove_tree_removes_a_deep_locked_tree_and_follows_no_link(tmp_path):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep").write_text("mine")
    top = tmp_path / "tree"
    top.mkdir()
    back = os.open(".", os.O_RDONLY)
    try:
        os.chdir(top)
        os.mkdir("locked")
        Path("locked/inside").write_text("x")
        os.chmod("locked", 0)
        for _ in range(3000):  # deeper than PATH_MAX allows a path to be
            os.mkdir("d")
            os.symlink(victim, "to-victim")
            os.chdir("d")
    finally:
        os.fchdir(back)
        os.close(back)
    remove_tree(top)
    assert not top.exists() and (victim / "keep").read_text() == "mine"


@pytest.mark.slow
def test_a_workspace_two_thousand_folders_deep_stops_its_child_and_is_removed(tmp_path,
                                                                               monkeypatch):
    """The child is stopped at the folder depth limit (the disk watchdog could not count it
    otherwise), the grading ends as a verdict, not a grader error, and no folder the grader
    made is left."""
    needs_namespaces()
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep").write_text("mine")
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    attack = DEEP_TREE_AT_IMPORT.replace("__VICTIM__", repr(str(victim)))
    folder = fills.write(tmp_path / "deep", fills.submission(appended={"trainer.py": attack}))
    grading = grade.grade_submission(folder, only=ONLY, jobs=1)
    assert [test.status for test in grading.tests] == ["failed"], grading.tests
    assert "(the folder depth limit" in grading.tests[0].message, grading.tests[0].message
    assert sorted(os.listdir(scratch)) == []
    assert (victim / "keep").read_text() == "mine"


# --- 3. one student cannot stop a batch -----------------------------------------------------------

@pytest.fixture(scope="module")
def zip_batch(tmp_path_factory):
    """A folder of zips graded by ``python -m course.grade --batch``: an honest student, a copy
    of them named ``_starter``, a corrupt zip, and one whose exception class is a formula; the
    metadata names the honest one with a formula and an email starting with ``+``."""
    if not isolation.available("namespaces"):
        pytest.skip("grades in the namespace sandbox: needs root on Linux")
    pytest.importorskip("yaml")
    root = tmp_path_factory.mktemp("zip-batch")
    export = root / "export"
    export.mkdir()
    reference = fills.submission()
    write_zip(export / "ada.zip", reference)
    write_zip(export / "_starter.zip", reference)
    corrupt_deflate(write_zip(export / "broken.zip", reference))
    write_zip(export / "formula.zip", fills.submission(
        appended={"trainer.py": RAISES_A_FORMULA}))
    (export / term.METADATA_FILE).write_text(
        "ada.zip:\n  :submitters:\n  - :name: '=HYPERLINK(\"http://evil.example\")'\n"
        "    :email: '+1@evil.example'\n    :sid: '-2+3'\n")
    out = root / "grades"
    done = subprocess.run([sys.executable, "-m", "course.grade", "--batch", str(export), "--out",
                           str(out), "--jobs", "1", "--only", ONLY[0]], cwd=REPO,
                          capture_output=True, text=True, timeout=600)
    return done, out


@pytest.mark.slow
def test_a_corrupt_zip_becomes_its_row_and_every_csv_is_written(zip_batch):
    done, out = zip_batch
    assert done.returncode == 0, done.stderr[-3000:]
    rows = {row["submission"]: row for row in read_csv(out / term.SCORES_CSV)}
    assert set(rows) == {"ada.zip", "_starter.zip", "broken.zip", "formula.zip"}
    assert "trainer.py could not be read from the zip" in rows["broken.zip"]["problem"] \
        or "could not" in rows["broken.zip"]["problem"], rows["broken.zip"]
    assert rows["ada.zip"]["score"] == rows["_starter.zip"]["score"] == "2.0"
    assert (out / term.STUDENTS_CSV).is_file() and (out / term.TESTS_CSV).is_file()


def killed_for_broken(path, out, **options):
    """A grading process that the kernel kills for memory when it grades ``broken``."""
    if Path(path).stem == "broken":
        os.kill(os.getpid(), signal.SIGKILL)
    return grade.grade_to_file(path, out, **options)


@pytest.mark.slow
def test_a_killed_grading_process_becomes_its_row_and_the_neighbour_is_graded(tmp_path,
                                                                              monkeypatch):
    needs_namespaces()
    export = tmp_path / "export"
    export.mkdir()
    write_zip(export / "broken.zip", fills.submission())
    write_zip(export / "honest.zip", fills.submission())
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    out = tmp_path / "grades"
    batch.grade_batch(export, out, worker=killed_for_broken, only=ONLY, jobs=1)
    rows = {row["student"]: row for row in read_csv(out / term.SCORES_CSV)}
    assert "grading process was killed" in rows["broken"]["problem"]
    assert rows["honest"]["score"] == "2.0" and not rows["honest"]["problem"]
    assert json.loads((out / "broken" / "results.json").read_text())["tests"] == []
    assert (out / term.TESTS_CSV).is_file() and (out / term.STUDENTS_CSV).is_file()
    assert os.listdir(scratch) == []


def test_the_graders_own_memory_limit_fits_its_container(monkeypatch):
    import resource

    set_to = []
    monkeypatch.setattr(isolation, "container_memory_mb", lambda: 768)
    monkeypatch.setattr(resource, "getrlimit",
                        lambda _: (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
    monkeypatch.setattr(resource, "setrlimit", lambda _, limits: set_to.append(limits))
    grade.limit_own_memory(grade.GRADER_MEMORY_MB)
    # the container's memory and what torch maps unused (the reference would not fit in 768 MB
    # of address space); the hard limit stays, so a child may still raise its own limit to
    # --memory-limit-mb
    fits = (768 + grade.UNUSED_ADDRESS_SPACE_MB) * 1024 * 1024
    assert set_to == [(fits, grade.GRADER_MEMORY_MB * 1024 * 1024)]


# --- 4. no CSV cell is a formula ------------------------------------------------------------------

@pytest.mark.slow
def test_an_exception_class_named_as_a_formula_runs_nothing_in_tests_csv(zip_batch):
    _, out = zip_batch
    assert formulas(out / term.TESTS_CSV) == []
    assert any(cell.startswith("'=HYPERLINK(") for cell in cells(out / term.TESTS_CSV))


@pytest.mark.slow
def test_names_and_emails_that_start_a_formula_run_nothing_in_scores_and_students_csv(
        zip_batch):
    _, out = zip_batch
    for name in (term.SCORES_CSV, term.STUDENTS_CSV):
        assert formulas(out / name) == [], name
        assert "'+1@evil.example" in cells(out / name) and "'-2+3" in cells(out / name)
    ada = next(row for row in read_csv(out / term.SCORES_CSV) if row["submission"] == "ada.zip")
    assert ada["score"] == "2.0" and ada["name"] == "'=HYPERLINK(\"http://evil.example\")"


def test_changed_csv_and_the_similarity_csv_run_no_formula(tmp_path):
    report.write_changed_csv([{"student": "@SUM(A1)", "changed_given_code": "-x"}],
                             tmp_path / "changed.csv")
    pair = similarity.Pair("=cmd|' /C calc'!A0", "\tb", {"trainer.py": 1.0,
                                                          "run_episode.py": None}, 1.0, 1.0, 1.0)
    similarity.write_csv(tmp_path / "similarity.csv", [pair])
    for name in ("changed.csv", "similarity.csv"):
        assert formulas(tmp_path / name) == [], name
    assert "'=cmd|' /C calc'!A0" in cells(tmp_path / "similarity.csv")


def test_numbers_stay_numbers_and_a_quoted_cell_reads_back_as_written(tmp_path):
    report.write_scores_csv([{"student": "-ada", "score": 2.0, "max_score": 2}],
                            tmp_path / "scores.csv")
    row = read_csv(tmp_path / "scores.csv")[0]
    assert (row["student"], row["score"], row["max_score"]) == ("'-ada", "2.0", "2")
    assert term.read_scores(tmp_path / "scores.csv")[0]["student"] == "-ada"


# --- 5. reserved names ----------------------------------------------------------------------------

@pytest.mark.slow
def test_a_submission_named_starter_is_renamed_and_the_similarity_check_keeps_its_starter(
        zip_batch):
    """Two identical submissions score 1.00, one of them named ``_starter``."""
    pytest.importorskip("copydetect")
    _, out = zip_batch
    rows = {row["submission"]: row["student"] for row in read_csv(out / term.SCORES_CSV)}
    assert rows["_starter.zip"] == "_starter-submission"
    done = subprocess.run([sys.executable, "-m", "course.similarity", str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    pairs = read_csv(out / "similarity.csv")
    copy = next(pair for pair in pairs
                if {pair["student_a"], pair["student_b"]} == {"_starter-submission",
                                                               "HYPERLINK_http_evil_example"})
    assert copy["combined"] == "1.00", pairs


def test_every_name_the_batch_output_uses_is_renamed(tmp_path):
    for name in ("diffs", "_starter", "scores.csv", "students.csv", "tests.csv", "changed.csv",
                 "similarity.md", "similarity.csv", "Scores.CSV"):
        (tmp_path / name).mkdir()
    students = {entry.student for entry in term.entries_in(tmp_path)}
    assert students == {f"{name}-submission" for name in os.listdir(tmp_path)}
