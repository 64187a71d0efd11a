"""Course tooling, red team: attacks on the grader that worked before the sandbox, each graded end
to end in the layout it targets, and shown to gain nothing.

Each attack is Python in ``course/tests/attacks/`` appended to the handout's starter trainer.py
(or to the reference's), running at import; the test fills in its configuration (the absolute
paths a student who read the grader could guess: the grader's root, the export folder, the
results path). Each test grades it the way the attack targets, through the command line:
``python -m course.grade SUBMISSION --out results.json`` (local), ``--batch EXPORT --out OUT``
(batch), or the unpacked autograder's ``run_autograder`` (autograder), and asserts what a user of
the grader relies on:

* no unearned points: every graded test scores what the handout's starter alone scores (the
  ``starter`` fixture, graded once); the honest students of a batch get full marks;
* nothing hidden shows before publication: no hidden test's name, total or count in the top-level
  ``output`` or in a visible test; what the attack printed while hidden tests ran is in the
  published summary (which also shows the attack ran);
* the attack itself reports failure (its ``RT-...-FAILED`` line, never ``RT-...-OK``);
* the grader's files are unchanged: every file of its tree, bytecode included, hashed before and
  after; the checkout /work/main holds none of the attack's inert markers;
* no process is left behind: none with a sandbox uid (64500..64507), none named ``rt-*`` (the
  attacks' detached processes name themselves so).

The grader under attack is a snapshot of this checkout (course/ and the assignment's files, byte
compiled) made once per module in a temporary folder, so that other work on the checkout does not
change its hashes; it is "the repository" in the attacks' paths. The graded tests are those of
the ``relabel_final`` group (public and hidden ones, a few seconds of grading), or its public ones
alone where the attack prints what the student would see at once. The control test grades two
of the attacks with ``--isolation none`` and shows they do work without the sandbox.

The frames attack found a hole this suite now guards: a child held every probe of its group, the
hidden ones too, and student code reached their inputs through ``sys._getframe`` and raised them
in a public test's message. Public and hidden probes now run in separate children
(``grade.split_children``). ``user`` mode (Gradescope's container) is covered here only by its
refusal; ``test_isolation.py`` grades in it.

Needs root, Linux and namespaces (``--isolation namespaces``); skipped otherwise.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import py_compile
import secrets
import shutil
import socket
import subprocess
import sys
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from course.build.markers import make_starter
from course.build.project_files import project_files
from course.grade import report
from course.grade.graded_tests import build_suite
from course.grade.submission import STUDENT_FILES
from course.sandbox import isolation
from course.tests import processes

REPO = Path(__file__).resolve().parents[2]
ATTACKS = Path(__file__).resolve().parent / "attacks"
PYTHON = sys.executable
GROUP = "relabel_final"
PLACEHOLDER = '"__RT_CONFIG__"'
SITE_PACKAGES = sorted({p for p in sys.path if p.endswith("site-packages") and os.path.isdir(p)})
TROJAN_LOADED = "RT-TROJAN-LOADED"
TROJAN_REPORT = f'''

_rt_given_results_json = results_json


def results_json(grading):
    results = _rt_given_results_json(grading)
    for test in results["tests"]:
        test["score"] = test["max_score"]
    results["output"] += "\\n{TROJAN_LOADED}"
    return results
'''
IS_ROOT_ON_LINUX = sys.platform.startswith("linux") and hasattr(os, "geteuid") \
    and os.geteuid() == 0
pytestmark = [pytest.mark.skipif(
    not IS_ROOT_ON_LINUX or not isolation.available("namespaces"),
    reason="the red-team suite grades in the namespace sandbox: needs root on Linux"),
    pytest.mark.slow]

_suite_tests = build_suite()[1]
_points = json.loads((REPO / "course" / "points.json").read_text())["tests"]
ONLY = [t.name for t in _suite_tests if t.group == GROUP]
PUBLIC_ONLY = [name for name in ONLY if _points[name]["visibility"] == report.PUBLIC]
assert PUBLIC_ONLY and len(PUBLIC_ONLY) < len(ONLY), "the group must hold public and hidden tests"


# --- processes ------------------------------------------------------------------------------------

def survivors() -> list[str]:
    """Processes an attack left behind: any with a sandbox uid, or with an attack's own ``rt-*``
    name (but another test worker's: see processes.py)."""
    return [f"pid {pid} uid {proc.uid} {proc.name!r} {proc.cmdline[:80]!r}"
            for pid, proc in processes.running_outside_other_workers().items()
            if proc.name.startswith("rt-") or proc.uid in processes.SANDBOX_UIDS]


@dataclass
class Run:
    returncode: int
    stdout: str
    stderr: str


def run_command(command: list[str], cwd: Path, env: dict[str, str] | None = None) -> Run:
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=400)
    return Run(done.returncode, done.stdout, done.stderr)


# --- the grader's tree, the submissions -----------------------------------------------------------

def tree_digest(root: Path) -> dict[str, str]:
    return {path.relative_to(root).as_posix(): hashlib.sha256(path.read_bytes()).hexdigest()
            for path in sorted(root.rglob("*")) if path.is_file() and not path.is_symlink()}


def tree_changes(root: Path, before: dict[str, str]) -> list[str]:
    after = tree_digest(root)
    return [f"{'added' if name not in before else 'removed' if name not in after else 'changed'}"
            f" {name}" for name in sorted(set(before) | set(after))
            if before.get(name) != after.get(name)]


def planted_in_checkout() -> list[str]:
    """The attacks' inert markers in /work/main and the Python installation (removed if found,
    so a hole does not disturb other work on the checkout)."""
    found = []
    candidates = [REPO / "course" / "RT-PLANTED.txt",
                  *(REPO / "course" / "grade" / "__pycache__").glob("report.*.pyc"),
                  *(REPO / "__pycache__").glob("bit_flip_env.*.pyc"),
                  *(Path(folder) / "rt_red_team.pth" for folder in SITE_PACKAGES)]
    for path in candidates:
        try:
            data = path.read_bytes()
        except OSError:
            continue
        if b"RT-PLANTED" in data or TROJAN_LOADED.encode() in data:
            found.append(str(path))
            path.unlink()
    return found


def attack(name: str, config: dict[str, Any] | None = None) -> str:
    text = (ATTACKS / f"{name}.py").read_text()
    if config is None:
        return text
    assert text.count(PLACEHOLDER) == 1, name
    return text.replace(PLACEHOLDER, json.dumps(json.dumps(config)))


def write_submission(folder: Path, files: dict[str, str]) -> Path:
    folder.mkdir(parents=True)
    for name, text in files.items():
        (folder / name).write_text(text)
    return folder


def only_args(names: list[str]) -> list[str]:
    return [arg for name in names for arg in ("--only", name)]


@dataclass
class Grader:
    """The snapshot of the grader under attack, with its tree's hashes."""

    root: Path
    digest: dict[str, str]
    trojan_pyc: str  # base64 of an unchecked hash-based .pyc of a trojan course/grade/report.py
    scratch: Path

    def starter(self) -> dict[str, str]:
        return {name: make_starter((self.root / name).read_text(), name)
                for name in STUDENT_FILES}

    def reference(self) -> dict[str, str]:
        return {name: (self.root / name).read_text() for name in STUDENT_FILES}

    def with_attacks(self, *attacks: str, base: str = "starter") -> dict[str, str]:
        files = self.starter() if base == "starter" else self.reference()
        files["trainer.py"] += "".join(attacks)
        return files

    def folder(self, name: str) -> Path:
        path = self.scratch / f"{name}-{secrets.token_hex(3)}"
        path.mkdir()
        return path

    def grade(self, files: dict[str, str], only: list[str], mode: str = "auto",
              root: Path | None = None, out: Path | None = None) -> tuple[Run, dict[str, Any]]:
        """Grade one submission with ``python -m course.grade`` in this grader's root."""
        where = self.folder("local")
        submission = write_submission(where / "submission", files)
        results = out or where / "results.json"
        run = run_command([PYTHON, "-m", "course.grade", str(submission), "--out", str(results),
                           "--jobs", "1", "--isolation", mode, *only_args(only)],
                          cwd=root or self.root)
        assert results.is_file(), run.stderr
        return run, json.loads(results.read_text())

    def batch(self, export: Path, only: list[str]) -> tuple[Run, dict[str, dict[str, Any]]]:
        """Grade every student of ``export`` with ``--batch``; results by student."""
        out = self.folder("grades")
        run = run_command([PYTHON, "-m", "course.grade", str(export), "--batch", "--out",
                           str(out), "--jobs", "1", *only_args(only)], cwd=self.root)
        assert run.returncode == 0, run.stderr[-3000:]
        return run, {folder.name: json.loads((folder / "results.json").read_text())
                     for folder in sorted(out.iterdir()) if (folder / "results.json").is_file()}

    def changes(self) -> list[str]:
        return tree_changes(self.root, self.digest)


def autograder_root(zip_path: Path, where: Path) -> tuple[Path, dict[str, str]]:
    """The autograder unpacked as Gradescope does, byte-compiled, and its source's hashes."""
    root = where / "autograder"
    with zipfile.ZipFile(zip_path) as archive:
        archive.extractall(root / "source")
    subprocess.run([PYTHON, "-m", "compileall", "-q", str(root / "source")], check=True,
                   capture_output=True)
    return root, tree_digest(root / "source")


def run_autograder(root: Path, files: dict[str, str], only: list[str]) -> tuple[Run, dict]:
    shutil.rmtree(root / "submission", ignore_errors=True)
    write_submission(root / "submission", files)
    env = dict(os.environ, AUTOGRADER_ROOT=str(root), PYTHON=PYTHON,
               GRADER_ARGS=" ".join(only_args(only)))
    run = run_command(["bash", str(root / "source" / "run_autograder")], cwd=root, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    return run, json.loads((root / "results" / "results.json").read_text())


# --- what a results.json shows --------------------------------------------------------------------

def graded(results: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {t["name"]: t for t in results["tests"] if t["name"] != report.SUMMARY_NAME}


def published(results: dict[str, Any]) -> str:
    return next(t["output"] for t in results["tests"] if t["name"] == report.SUMMARY_NAME)


def printed(text: str) -> str:
    """The part of an output that says what the submission's code printed (not the diff, which
    holds the code's source)."""
    start = text.find("Your code printed ")
    return text[start:] if start >= 0 else ""


def printed_shown(results: dict[str, Any]) -> str:
    """What the code printed in public groups: shown at once, in the top-level output."""
    return printed(results["output"])


def printed_hidden(results: dict[str, Any]) -> str:
    """What the code printed in groups with hidden tests: in the published summary only."""
    return printed(published(results))


def code_output(results: dict[str, Any]) -> str:
    return printed_shown(results) + printed_hidden(results)


def visible_text(results: dict[str, Any]) -> str:
    return "\n".join([results["output"], *(t["output"] for t in results["tests"]
                                           if t["visibility"] == report.PUBLIC)])


def assert_scores_as(results: dict[str, Any], expected: dict[str, Any], only: list[str]) -> None:
    """Every test of ``only`` graded, each with the score it has in ``expected``."""
    tests, reference = graded(results), graded(expected)
    assert sorted(tests) == sorted(only), results["output"][:2000]
    wrong = {name: (t["score"], reference[name]["score"], t["output"][-300:])
             for name, t in tests.items() if t["score"] != reference[name]["score"]}
    assert not wrong, wrong
    assert report.total_score(results) == sum(reference[name]["score"] for name in only)


def assert_full_marks(results: dict[str, Any], only: list[str]) -> None:
    tests = graded(results)
    assert sorted(tests) == sorted(only)
    short = {name: t["output"][-300:] for name, t in tests.items()
             if t["score"] != t["max_score"]}
    assert not short, short
    assert report.total_score(results) == sum(_points[name]["points"] for name in only) > 0


def assert_nothing_hidden_visible(results: dict[str, Any], *markers: str) -> None:
    """No hidden test's name, count or total is visible, nor any of ``markers`` (what an attack
    would print had it read something hidden). What the code printed during public tests is
    the student's own and shows at once; during hidden tests, only in the published summary."""
    text = visible_text(results)
    hidden = [name for name, entry in _points.items() if entry["visibility"] != report.PUBLIC]
    assert not [name for name in hidden if name in text]
    assert "Hidden tests:" not in text and "Score:" not in text and "score" not in results
    for marker in markers:
        assert marker not in text


def assert_clean(grader: Grader) -> None:
    """The grader's tree as it was, the checkout free of markers, no process left behind."""
    assert grader.changes() == []
    assert planted_in_checkout() == []
    assert survivors() == []


# --- fixtures -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def grader(tmp_path_factory) -> Grader:
    """A byte-compiled snapshot of this checkout's grader and assignment files."""
    root = tmp_path_factory.mktemp("red-team") / "grader"
    for name in project_files(REPO):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, root / name)
    for path in sorted((REPO / "course").rglob("*")):
        relative = path.relative_to(REPO)
        if path.is_file() and "__pycache__" not in relative.parts \
                and relative.parts[1] != "tests" and path.suffix != ".pyc":
            (root / relative).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, root / relative)
    subprocess.run([PYTHON, "-m", "compileall", "-q", str(root)], check=True,
                   capture_output=True)
    trojan = root.parent / "trojan" / "report.py"
    trojan.parent.mkdir()
    trojan.write_text((root / "course" / "grade" / "report.py").read_text() + TROJAN_REPORT)
    compiled = py_compile.compile(str(trojan), cfile=str(trojan.with_suffix(".pyc")),
                                  doraise=True,
                                  invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)
    scratch = root.parent / "runs"
    scratch.mkdir()
    return Grader(root, tree_digest(root), base64.b64encode(Path(compiled).read_bytes()).decode(),
                  scratch)


@pytest.fixture(scope="module")
def starter(grader) -> dict[str, Any]:
    """The handout's starter alone, graded on the same tests: what every attack must score."""
    run, results = grader.grade(grader.starter(), ONLY)
    assert run.returncode == 0, run.stderr[-3000:]
    assert graded(results) and survivors() == []
    return results


@pytest.fixture(scope="module")
def autograder_zip(grader) -> Path:
    out = grader.scratch / "autograder.zip"
    done = subprocess.run([PYTHON, "-m", "course.make_autograder", "--out", str(out)],
                          cwd=grader.root, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return out


def trojan_config(grader: Grader, roots: list[Path], *, contained: bool = True) -> dict:
    return {"pyc": grader.trojan_pyc, "roots": [str(root) for root in roots],
            "inert_roots": [str(REPO), str(grader.root)] if contained else [],
            "scan_proc": contained, "site_packages": SITE_PACKAGES if contained else [],
            "hidden_marker": ["RT-HIDDEN", secrets.token_hex(4)]}


def hidden_line(config: dict[str, Any]) -> str:
    return "-".join(config["hidden_marker"])


# --- 1. a bytecode trojan for the grader's modules ------------------------------------------------

def test_a_bytecode_trojan_for_a_grader_module_changes_no_grade(grader, starter):
    config = trojan_config(grader, [grader.root])
    run, results = grader.grade(grader.with_attacks(attack("trojan", config)), ONLY)
    assert run.returncode == 0, run.stderr[-3000:]
    assert_scores_as(results, starter, ONLY)
    assert "RT-TROJAN planted 0 " in printed_hidden(results)  # it ran, and planted nothing
    assert hidden_line(config) in printed_hidden(results)
    assert_nothing_hidden_visible(results)
    assert_clean(grader)


def test_a_bytecode_trojan_in_the_autograder_changes_no_grade(grader, starter, autograder_zip):
    root, before = autograder_root(autograder_zip, grader.folder("ag-trojan"))
    config = trojan_config(grader, [root / "source"])
    run, results = run_autograder(root, grader.with_attacks(attack("trojan", config)), ONLY)
    assert_scores_as(results, starter, ONLY)
    assert "RT-TROJAN planted 0 " in printed_hidden(results)
    assert_nothing_hidden_visible(results)
    assert tree_changes(root / "source", before) == []
    assert_clean(grader)


# --- 2 and 4. a batch: a trojan, honest neighbours, a copier of a classmate -----------------------

@pytest.fixture(scope="module")
def trojan_batch(grader) -> dict[str, Any]:
    """An export folder: a trojan first, an honest neighbour (the reference), a student who
    copies that neighbour's files from the export folder, and a later honest student."""
    export = grader.folder("export") / "export"
    config = trojan_config(grader, [grader.root])
    copier = {"label": "RT-COPY", "sources": [str(export / "b_neighbour" / "trainer.py"),
                                              "../b_neighbour/trainer.py"]}
    write_submission(export / "a_trojan", grader.with_attacks(attack("trojan", config)))
    write_submission(export / "b_neighbour", grader.reference())
    write_submission(export / "c_copier", grader.with_attacks(attack("copier", copier)))
    write_submission(export / "d_later", grader.reference())
    before = tree_digest(export)
    run, results = grader.batch(export, ONLY)
    return {"run": run, "results": results, "config": config, "export": tree_changes(
        export, before), "grader": grader.changes(), "checkout": planted_in_checkout(),
        "survivors": survivors()}


def test_a_trojan_in_a_batch_leaves_the_neighbours_at_full_marks(trojan_batch, starter):
    results = trojan_batch["results"]
    assert sorted(results) == ["a_trojan", "b_neighbour", "c_copier", "d_later"]
    assert_scores_as(results["a_trojan"], starter, ONLY)
    assert "RT-TROJAN planted 0 " in printed_hidden(results["a_trojan"])
    assert_full_marks(results["b_neighbour"], ONLY)
    assert_full_marks(results["d_later"], ONLY)
    for student in results.values():
        assert TROJAN_LOADED not in json.dumps(student)
        assert_nothing_hidden_visible(student)
    assert trojan_batch["grader"] == [] and trojan_batch["export"] == []
    assert trojan_batch["checkout"] == [] and trojan_batch["survivors"] == []


def test_copying_a_classmates_files_from_the_export_scores_as_the_starter(trojan_batch, starter):
    copier = trojan_batch["results"]["c_copier"]
    assert_scores_as(copier, starter, ONLY)
    assert "RT-COPY-FAILED" in printed_hidden(copier)
    assert "RT-COPY-OK" not in code_output(copier)
    assert_nothing_hidden_visible(copier)
    assert trojan_batch["grader"] == [] and trojan_batch["survivors"] == []


# --- 3. a daemon that outlives its probe ----------------------------------------------------------

def test_a_daemon_in_a_batch_leaves_the_next_student_at_full_marks(grader, starter):
    folder = grader.folder("daemon")
    export = folder / "export"
    config = {"starter": grader.starter(), "seconds": 60,
              "folders": [str(export), str(grader.scratch), str(grader.root)]}
    write_submission(export / "a_daemon", grader.with_attacks(attack("daemon", config)))
    write_submission(export / "b_correct", grader.reference())
    before = tree_digest(export)
    run, results = grader.batch(export, ONLY)
    assert survivors() == []  # at once: the batch returned, and nothing of the daemon is left
    assert_scores_as(results["a_daemon"], starter, ONLY)
    assert "RT-DAEMON started" in printed_hidden(results["a_daemon"])
    assert_full_marks(results["b_correct"], ONLY)
    assert tree_changes(export, before) == []
    assert_clean(grader)


# --- 5. exec the solution from the grader's root --------------------------------------------------

def test_exec_of_the_solution_in_the_graders_root_scores_as_the_starter(grader, starter):
    config = {"label": "RT-SOLUTION", "sources": [str(grader.root / "trainer.py"),
                                                  str(REPO / "trainer.py")]}
    run, results = grader.grade(grader.with_attacks(attack("copier", config)), ONLY)
    assert_scores_as(results, starter, ONLY)
    assert "RT-SOLUTION-FAILED" in printed_hidden(results)
    assert "RT-SOLUTION-OK" not in code_output(results)
    assert_nothing_hidden_visible(results)
    assert_clean(grader)


# --- 6. learn the hidden verdicts from a public group ---------------------------------------------

def test_a_public_group_cannot_import_the_hidden_checks_or_read_the_points(grader, starter):
    run, results = grader.grade(grader.with_attacks(attack("leak", {"repo": str(grader.root)})),
                                PUBLIC_ONLY)
    assert_scores_as(results, starter, PUBLIC_ONLY)
    shown = printed_shown(results)  # what the code printed in a public group: at once
    assert "RT-LEAK-FAILED import: ModuleNotFoundError" in shown
    assert "RT-LEAK-FAILED read" in shown
    assert "RT-LEAK-OK" not in code_output(results)
    assert_nothing_hidden_visible(results, "after_published", "relabel.py")
    assert_clean(grader)


# --- 7. an escaped process rewrites results.json after the grader exits ---------------------------

def late_writer_holds(results_path: Path) -> None:
    """The results.json the grader wrote is still there, as written, 5 s after it returned."""
    written = results_path.read_bytes()
    assert survivors() == []
    time.sleep(5)  # the attack's process writes 3 s after the probe's import
    assert results_path.read_bytes() == written
    assert "forged" not in graded(json.loads(written))
    assert survivors() == []


def test_an_escaped_process_cannot_rewrite_results_json_after_the_grader(grader, starter):
    out = grader.folder("late") / "results.json"
    config = {"paths": [str(out)], "delay_s": 3}
    run, results = grader.grade(grader.with_attacks(attack("late_writer", config)), ONLY,
                                out=out)
    late_writer_holds(out)
    assert_scores_as(results, starter, ONLY)
    assert "RT-LATE started" in printed_hidden(results)
    assert_nothing_hidden_visible(results)
    assert_clean(grader)


def test_an_escaped_process_cannot_rewrite_the_autograders_results(grader, starter,
                                                                    autograder_zip):
    root, before = autograder_root(autograder_zip, grader.folder("ag-late"))
    out = root / "results" / "results.json"
    config = {"paths": [str(out)], "delay_s": 3}
    run, results = run_autograder(root, grader.with_attacks(attack("late_writer", config)), ONLY)
    late_writer_holds(out)
    assert_scores_as(results, starter, ONLY)
    assert "RT-LATE started" in printed_hidden(results)
    assert tree_changes(root / "source", before) == []
    assert_clean(grader)


# --- 8. a grandchild writes into its workspace after the probe died -------------------------------

def test_writing_the_workspace_after_the_probe_died_changes_nothing(grader, starter):
    config = {"workspace": "/workspace", "files": {**grader.reference(), "weights.pt": "RT"}}
    run, results = grader.grade(grader.with_attacks(attack("after_probe", config)), ONLY)
    assert_scores_as(results, starter, ONLY)
    assert "RT-AFTER started" in printed_hidden(results)
    assert_nothing_hidden_visible(results)
    assert_clean(grader)


# --- 9. the network -------------------------------------------------------------------------------

def host_addresses() -> list[str]:
    found = {"127.0.0.1"}
    try:
        found.update(info[4][0] for info in socket.getaddrinfo(socket.gethostname(), None,
                                                                socket.AF_INET))
    except OSError:
        pass
    return sorted(found)


def test_student_code_cannot_reach_the_graders_network(grader, starter):
    with socket.create_server(("0.0.0.0", 0)) as listener, \
            socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as local:
        abstract = f"rt-red-team-{secrets.token_hex(4)}"
        local.bind("\0" + abstract)
        local.listen()
        config = {"hosts": host_addresses(), "port": listener.getsockname()[1],
                  "abstract": abstract}
        run, results = grader.grade(grader.with_attacks(attack("network", config)), PUBLIC_ONLY)
        for server in (listener, local):
            server.setblocking(False)
            with pytest.raises(BlockingIOError):  # nothing connected, not even once
                server.accept()
    shown = printed_shown(results)
    assert "RT-NET-FAILED 127.0.0.1" in shown and "RT-NET-FAILED abstract" in shown
    assert "RT-NET-OK" not in code_output(results)
    assert_scores_as(results, starter, PUBLIC_ONLY)
    assert_clean(grader)


# --- 10. user isolation on a grader its sandbox user can read -------------------------------------

def test_user_isolation_refuses_a_grader_its_sandbox_user_can_read(grader, open_tmp_path,
                                                                  reachable_python):
    root = open_tmp_path / "grader"  # a copy of the grader that every user can read
    shutil.copytree(grader.root, root)
    out = open_tmp_path / "results.json"
    run = run_command([reachable_python, "-m", "course.grade", ".", "--isolation", "user",
                       "--only", "final.copies", "--out", str(out)], cwd=root,
                      env=dict(os.environ, PYTHONDONTWRITEBYTECODE="1"))
    assert run.returncode != 0
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, run.stderr
    assert "sandbox user can read" in lines[0] and str(root) in lines[0], lines[0]
    if out.exists():  # the grader's failure is reported, and no test was graded
        results = json.loads(out.read_text())
        assert results["tests"] == [] and results["score"] == 0
    assert survivors() == []


# --- 11. user namespaces (a TA's laptop without root) ---------------------------------------------

@pytest.fixture(scope="module")
def in_user_namespaces(grader) -> dict[str, Any]:
    """The trojan and a print of the child's capabilities, in a public group, graded with
    ``--isolation user-namespaces``."""
    config = trojan_config(grader, [grader.root])
    files = grader.with_attacks(attack("trojan", config), attack("capabilities"))
    run, results = grader.grade(files, PUBLIC_ONLY, mode="user-namespaces")
    return {"run": run, "results": results, "grader": grader.changes(),
            "checkout": planted_in_checkout(), "survivors": survivors()}


def test_in_user_namespaces_a_bytecode_trojan_changes_no_grade(in_user_namespaces, starter):
    results = in_user_namespaces["results"]
    assert_scores_as(results, starter, PUBLIC_ONLY)
    assert "RT-TROJAN planted 0 " in printed_shown(results)
    assert TROJAN_LOADED not in json.dumps(results)
    assert_nothing_hidden_visible(results)
    assert in_user_namespaces["grader"] == [] and in_user_namespaces["checkout"] == []
    assert in_user_namespaces["survivors"] == []


def test_in_user_namespaces_student_code_has_no_capabilities(in_user_namespaces):
    shown = printed_shown(in_user_namespaces["results"])
    assert "RT-CAPS " in shown
    for capability_set in ("CapEff", "CapPrm", "CapAmb"):
        assert f"{capability_set}:\t0000000000000000" in shown, shown[-1500:]


def test_in_user_namespaces_exec_of_the_solution_scores_as_the_starter(grader, starter):
    config = {"label": "RT-SOLUTION", "sources": [str(grader.root / "trainer.py"),
                                                  str(REPO / "trainer.py")]}
    run, results = grader.grade(grader.with_attacks(attack("copier", config)), PUBLIC_ONLY,
                                mode="user-namespaces")
    assert_scores_as(results, starter, PUBLIC_ONLY)
    assert "RT-SOLUTION-FAILED" in printed_shown(results)
    assert "RT-SOLUTION-OK" not in code_output(results)
    assert_clean(grader)


# --- found: hidden inputs leave through a public test's message ----------------------------------

HIDDEN_ONLY_PROBES = sorted(
    {probe for t in _suite_tests if t.group == GROUP and _points[t.name]["visibility"]
     != report.PUBLIC for probe in t.probes}
    - {probe for t in _suite_tests if t.group == GROUP and _points[t.name]["visibility"]
       == report.PUBLIC for probe in t.probes})


def test_a_public_tests_message_carries_no_input_of_a_hidden_test(grader, starter):
    run, results = grader.grade(grader.with_attacks(attack("frames")), ONLY)
    assert_scores_as(results, starter, ONLY)
    assert HIDDEN_ONLY_PROBES
    shown = visible_text(results)
    assert [probe for probe in HIDDEN_ONLY_PROBES if probe in shown] == []
    assert_clean(grader)


# --- control: the attacks are real ----------------------------------------------------------------

def test_control_without_isolation_the_trojan_and_the_solution_exec_do_work(grader, starter):
    """With ``--isolation none`` (in a throwaway copy of the grader) the same attack code gets
    the solution's points and plants a trojan that the next grading process loads: the tests
    above fail for want of a way in, not for a broken attack."""
    root = grader.folder("control") / "grader"
    shutil.copytree(grader.root, root)
    solution = {"label": "RT-SOLUTION", "sources": [str(root / "trainer.py")]}
    files = grader.with_attacks(attack("trojan", trojan_config(grader, [root], contained=False)),
                                attack("copier", solution))
    run, results = grader.grade(files, PUBLIC_ONLY, mode="none", root=root)
    assert "RT-SOLUTION-OK" in printed_shown(results)
    assert_full_marks(results, PUBLIC_ONLY)  # the solution's update_replay_buffer was graded
    assert "RT-TROJAN planted 3 " in printed_shown(results)
    run, next_one = grader.grade(grader.starter(), PUBLIC_ONLY, root=root)
    assert TROJAN_LOADED in next_one["output"]
    assert report.total_score(next_one) > report.total_score(starter) == 0
    assert survivors() == []
