"""Course tooling: the generated handout installs, stops at the first TODO, and its public tests
of the TODO code fail while every other public test passes."""

import importlib.util
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
import zipfile
from pathlib import Path

import pytest

from course.build import make_handout
from course.build.markers import MarkerErrors, make_starter
from course.build.project_files import project_files

pytestmark = pytest.mark.slow  # grades submissions end to end

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return make_handout.build(tmp_path_factory.mktemp("dist"))


@pytest.fixture(scope="module")
def handout(built):
    return built[0]


def run(handout, *args, timeout=300):
    return subprocess.run([sys.executable, *args], cwd=handout, capture_output=True, text=True,
                          timeout=timeout)


def test_handout_holds_the_assignment_and_none_of_the_course_tooling(handout, built):
    names = {p.relative_to(handout).as_posix() for p in handout.rglob("*") if p.is_file()}
    assert {"main.py", "trainer.py", "run_episode.py", "requirements.txt", "test_installation.py",
            "tests/conftest.py", "tests/test_update_replay_buffer.py"} <= names
    assert not {n for n in names if n.startswith(("course/", ".ci/", "dist/", "logs/"))}
    assert not {n for n in names if "__pycache__" in n}
    with zipfile.ZipFile(built[1]) as archive:
        assert sorted(archive.namelist()) == sorted(f"handout/{n}" for n in names)


def test_handout_leaves_out_the_research_scripts_and_every_reference_figure(handout):
    names = {p.relative_to(handout).as_posix() for p in handout.rglob("*") if p.is_file()}
    assert not {n for n in names if n.startswith("research/")}
    assert not {n for n in names if n.endswith((".png", ".pdf", ".gif"))}


def test_handout_pyproject_names_only_test_folders_the_handout_has(handout):
    text = (handout / "pyproject.toml").read_text(encoding="utf-8")
    assert 'testpaths = ["tests"]\n' in text
    assert "research" not in text


def test_handout_markdown_has_no_instructor_passage(handout):
    for name in ("README.md", "HOMEWORK.md"):
        text = (handout / name).read_text(encoding="utf-8")
        assert "INSTRUCTOR" not in text
        assert "course/" not in text and "research/" not in text, name


def copy_of_the_repository(tmp_path: Path) -> Path:
    """The assignment's files in a folder without git, which the builder walks."""
    root = tmp_path / "repo"
    for name in project_files(REPO):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_bytes((REPO / name).read_bytes())
    return root


def solution_line(name: str, fragment: str) -> str:
    return next(line for line in (REPO / name).read_text().splitlines() if fragment in line)


@pytest.mark.parametrize("leak_file", ["notes.py", "HOMEWORK.md"])
def test_build_refuses_a_handout_that_repeats_a_line_of_a_solution(tmp_path, leak_file):
    root = copy_of_the_repository(tmp_path)
    answer = solution_line("run_episode.py", ".argmax(").strip()
    with open(root / leak_file, "a", encoding="utf-8") as file:
        file.write(f"\ndef greedy(q_net, state_and_goal):\n    {answer}\n")  # re-indented
    with pytest.raises(MarkerErrors) as raised:
        make_handout.build(tmp_path / "dist", root)
    [error] = raised.value.errors
    assert error.path == leak_file and "run_episode.py:" in error.message
    assert not (tmp_path / "dist" / "handout").exists()


@pytest.mark.parametrize("name", ["trainer.py", "run_episode.py"])
def test_student_files_are_the_starters(handout, name):
    source = (REPO / name).read_bytes().decode("utf-8")
    assert (handout / name).read_bytes().decode("utf-8") == make_starter(source, name)


def test_handout_is_ruff_clean(handout):
    if importlib.util.find_spec("ruff") is None:
        pytest.skip("ruff is not installed (CI installs it)")
    result = run(handout, "-m", "ruff", "check", "--no-cache", ".")
    assert result.returncode == 0, result.stdout + result.stderr


def test_installation_check_passes_in_the_handout(handout):
    result = run(handout, "test_installation.py")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Dependencies successfully installed!" in result.stdout


def test_main_stops_at_once_at_the_first_todo(handout, tmp_path):
    result = run(handout, "main.py", "--num_bits", "4", "--num_epochs", "2", "--log_dir",
                 str(tmp_path), timeout=120)
    assert result.returncode != 0
    assert "NotImplementedError: run_episode: take one greedy step" in result.stderr
    assert "epoch 1/2" not in result.stdout  # no epoch finished


def junit_outcomes(report):
    """test id -> "passed", "failed", "error" or "skipped" from a pytest JUnit XML report."""
    outcomes = {}
    for case in ElementTree.parse(report).iter("testcase"):
        module = case.get("classname", "").replace(".", "/")
        outcome = "passed"
        for child in case:
            if child.tag in ("failure", "error", "skipped"):
                outcome = child.tag if child.tag != "failure" else "failed"
        outcomes[f"{module}.py::{case.get('name')}"] = outcome
    return outcomes


def test_public_tests_of_todo_code_fail_and_all_others_pass(handout, tmp_path):
    collected = run(handout, "-m", "pytest", "-p", "no:cacheprovider", "--collect-only", "-q",
                    "-m", "student_code")
    assert collected.returncode == 0, collected.stdout + collected.stderr  # nothing fails to import
    marked = {line for line in collected.stdout.splitlines() if "::" in line}
    assert len(marked) > 40
    # The marked and the unmarked tests run at the same time, in two processes.
    processes = {
        selection: subprocess.Popen(
            [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", "-m", selection,
             f"--junitxml={tmp_path / (selection.replace(' ', '_') + '.xml')}"],
            cwd=handout, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for selection in ("student_code", "not student_code")
    }
    output = {selection: process.communicate(timeout=600)[0]
              for selection, process in processes.items()}

    outcomes = junit_outcomes(tmp_path / "student_code.xml")
    assert set(outcomes) == marked
    # Marked tests fail: as a failed assertion or in their fixture's setup, never by passing.
    assert not [t for t, o in outcomes.items() if o in ("passed", "skipped")], \
        output["student_code"][-3000:]
    outcomes = junit_outcomes(tmp_path / "not_student_code.xml")
    assert len(outcomes) > 100
    assert not [t for t, o in outcomes.items() if o in ("failed", "error")], \
        output["not student_code"][-3000:]
