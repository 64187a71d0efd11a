"""The tooling's tests share the public tests' settings (MuJoCo's headless backend), and a Python
that the sandbox users can run, for the tests that grade in ``user`` mode.

With pytest-xdist installed (course/requirements.txt), ``python -m pytest`` runs the suite in two
processes, a test file each at a time: in one process a grading mostly keeps one core busy,
and a second file at once keeps the other busy too. ``-n 0`` runs it in one process, ``-n 4`` in
four. The handout has no such file, so a student's ``python -m pytest`` stays one process.
"""

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

import tests.conftest  # noqa: F401
from course.sandbox import isolation

WORKERS = 2


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config: pytest.Config) -> None:
    """``-n 2 --dist loadfile`` unless the command line chose: a file's module-scoped gradings
    are made once, in the process that runs all of that file's tests."""
    if not config.pluginmanager.hasplugin("xdist") or hasattr(config, "workerinput"):
        return
    if config.option.numprocesses is not None or config.option.collectonly \
            or config.option.usepdb:
        return
    config.option.numprocesses = WORKERS
    if config.option.dist == "no":
        config.option.dist = "loadfile"


def _copy_tree(source: Path, target: Path) -> None:
    """Hard links where the file system allows them (instant, no space), else a copy."""
    done = subprocess.run(["cp", "-al", str(source), str(target)], capture_output=True)
    if done.returncode != 0:
        shutil.rmtree(target, ignore_errors=True)
        shutil.copytree(source, target, symlinks=True)


@pytest.fixture(scope="session")
def reachable_python():
    """A Python with this environment's packages that every user can run: this interpreter when
    a sandbox user can reach it, else a copy of it and of its venv in a folder of the test's own
    under /tmp (the clone, or the Python installation, may sit in a private folder such as a
    0700 home folder, which a sandbox user cannot enter). Changes no mode outside that folder."""
    if not isolation.unreachable_by_others([sys.executable, *isolation.python_folders()]):
        yield sys.executable
        return
    if sys.prefix == sys.base_prefix:
        pytest.skip("this Python is in a folder other users cannot enter, and it is no venv "
                    "this test could copy: run the tests from a venv, or with a Python every "
                    "user can reach")
    folder = Path(tempfile.mkdtemp(prefix="reachable-python-", dir="/tmp"))
    try:
        folder.chmod(0o755)
        base, venv = folder / "base", folder / "venv"
        _copy_tree(Path(sys.base_prefix), base)
        _copy_tree(Path(sys.prefix), venv)
        real = Path(os.path.realpath(sys.executable))
        python = base / real.relative_to(os.path.realpath(sys.base_prefix))
        config = (venv / "pyvenv.cfg").read_text().splitlines()
        (venv / "pyvenv.cfg").unlink()  # a hard link: writing it would change the original
        (venv / "pyvenv.cfg").write_text("".join(
            f"home = {python.parent}\n" if line.startswith("home") else f"{line}\n"
            for line in config if not line.startswith(("executable", "command"))))
        for link in (venv / "bin").iterdir():
            if link.is_symlink() and link.name.startswith("python"):
                link.unlink()
                link.symlink_to(python)
        problems = isolation.unreachable_by_others([str(venv / "bin" / "python")])
        if problems:
            pytest.skip(f"could not prepare a Python other users can run ({problems[0]})")
        yield str(venv / "bin" / "python")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture
def open_tmp_path():
    """A temporary folder every user can enter (pytest's own ``tmp_path`` sits in a 0700
    folder): for a layout whose protection must come from the grader's own modes alone."""
    folder = Path(tempfile.mkdtemp(prefix="open-", dir="/tmp"))
    folder.chmod(0o755)
    yield folder
    subprocess.run(["rm", "-rf", "--one-file-system", str(folder)], check=False)
