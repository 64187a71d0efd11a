"""Course tooling: the digest that gates the tables made by grading (course/docs/graded_tables.py)
changes with what grading reads, and only with that."""

import shutil
from pathlib import Path

import pytest

from course.build.project_files import project_files
from course.docs import graded_tables, one_slip

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def root(tmp_path):
    """A copy of the assignment's files and of the table's rows."""
    for name in [*project_files(REPO), *one_slip.TABLE.modules]:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(REPO / name, tmp_path / name)
    return tmp_path


def digest(root):
    return graded_tables.inputs_digest(one_slip.TABLE, root)


def append(path: Path, text: str) -> None:
    path.write_text(path.read_text() + text)


def test_a_code_change_of_the_reference_changes_the_digest(root):
    before = digest(root)
    append(root / "trainer.py", "\nEXTRA = 1\n")
    assert digest(root) != before


def test_a_code_change_of_a_given_module_the_student_code_imports_changes_the_digest(root):
    before = digest(root)
    append(root / "replay_buffer.py", "\nEXTRA = 1\n")
    assert digest(root) != before


def test_a_change_of_the_rows_changes_the_digest(root):
    before = digest(root)
    append(root / "course" / "docs" / "one_slip.py", "\nEXTRA = 1\n")
    assert digest(root) != before


def test_a_new_comment_or_blank_line_keeps_the_digest(root):
    before = digest(root)
    append(root / "trainer.py", "\n# A new hint.\n\n")
    assert digest(root) == before


def test_a_file_grading_never_reads_keeps_the_digest(root):
    before = digest(root)
    append(root / "experiments.py", "\nEXTRA = 1\n")
    (root / "expected_results.json").write_text("{}")
    assert digest(root) == before


def test_a_table_without_its_digest_line_is_stale(root):
    readme = root / "course" / "README.md"
    text = (REPO / "course" / "README.md").read_text()
    block = graded_tables.readme_block(one_slip.TABLE, text)
    readme.write_text(text.replace(block, graded_tables.without_digest(block)))
    assert "names no digest" in graded_tables.staleness(one_slip.TABLE, root)


def test_a_missing_readme_is_named(root):
    assert "missing" in graded_tables.staleness(one_slip.TABLE, root)
