"""Course tooling: a release builds the handout and the autograder from one commit, stamped."""

import json
import subprocess
import zipfile
from pathlib import Path

import pytest

from course.build import release
from course.build.markers import find_regions
from course.build.project_files import project_files
from course.docs import nonsense, one_slip
from course.docs.generated_docs import markers

pytestmark = pytest.mark.slow  # grades submissions end to end

REPO = Path(__file__).resolve().parents[2]


def git(root: Path, *args: str) -> None:
    subprocess.run(["git", "-c", "user.name=TA", "-c", "user.email=ta@example.org", *args],
                   cwd=root, check=True, capture_output=True, timeout=60)


@pytest.fixture
def repository(tmp_path):
    """A committed copy of the assignment's files in a git repository of its own."""
    root = tmp_path / "repo"
    # and the pages and rows of the graded tables, whose digest a release checks
    tables = {*one_slip.TABLE.modules, *nonsense.TABLE.modules, "course/README.md"}
    for name in [*project_files(REPO), ".gitignore", *sorted(tables)]:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_bytes((REPO / name).read_bytes())
    git(root, "init", "-q")
    git(root, "add", "-A")
    git(root, "commit", "-q", "-m", "assignment")
    return root


def stamps(out: Path) -> tuple[str, dict]:
    handout_stamp = (out / "handout" / release.VERSION_FILE).read_text().splitlines()[0]
    with zipfile.ZipFile(out / "handout.zip") as archive:
        assert archive.read(f"handout/{release.VERSION_FILE}").decode().startswith(handout_stamp)
    with zipfile.ZipFile(out / "autograder.zip") as archive:
        autograder_stamp = json.loads(archive.read(release.AUTOGRADER_VERSION_FILE))
    return handout_stamp, autograder_stamp


def test_handout_and_autograder_carry_the_same_version_of_the_commit(repository, tmp_path):
    version = release.build(tmp_path / "out", repository)
    handout_stamp, autograder_stamp = stamps(tmp_path / "out")
    assert handout_stamp == autograder_stamp["version"] == version["version"]
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repository, capture_output=True,
                          text=True, check=True).stdout.strip()
    assert autograder_stamp["commit"] == head and not autograder_stamp["dirty"]


def test_a_tree_with_uncommitted_changes_is_refused(repository, tmp_path):
    with open(repository / "trainer.py", "a") as file:
        file.write("\n")
    with pytest.raises(ValueError, match="--allow-dirty"):
        release.build(tmp_path / "out", repository)
    assert not (tmp_path / "out").exists()


def test_an_untracked_file_is_refused_too(repository, tmp_path):
    (repository / "submissions").mkdir()
    (repository / "submissions" / "trainer.py").write_text("# a student's work\n")
    with pytest.raises(ValueError, match="untracked"):
        release.build(tmp_path / "out", repository)


def test_allow_dirty_builds_and_says_so(repository, tmp_path):
    with open(repository / "trainer.py", "a") as file:
        file.write("\n")
    version = release.build(tmp_path / "out", repository, allow_dirty=True)
    assert version["dirty"] and version["version"].endswith("-dirty")
    assert stamps(tmp_path / "out")[1]["dirty"]


def test_an_edited_prompt_gives_a_new_version_in_both_zips(repository, tmp_path):
    before = release.build(tmp_path / "before", repository)
    source = (repository / "trainer.py").read_text()
    region = find_regions(source, "trainer.py")[-1]
    lines = source.splitlines(keepends=True)
    todo = next(i for i in range(region.begin, region.end) if "# TODO:" in lines[i])
    lines.insert(todo + 1, f"{region.indent}# A new hint.\n")
    (repository / "trainer.py").write_text("".join(lines))
    git(repository, "commit", "-q", "-am", "a new hint")
    after = release.build(tmp_path / "after", repository)
    assert after["content_sha256"] != before["content_sha256"]
    with zipfile.ZipFile(tmp_path / "after" / "autograder.zip") as archive:
        assert "# A new hint." in archive.read("trainer.py").decode()
    assert "# A new hint." in (tmp_path / "after" / "handout" / "trainer.py").read_text()


def test_a_homework_table_that_disagrees_with_the_points_file_is_refused(repository, tmp_path):
    homework = repository / "HOMEWORK.md"
    text = homework.read_text()
    marker = markers("grading")[0]
    begin = text.index(marker) + len(marker)
    homework.write_text(text[:begin] + "\n| a table typed in by hand |" + text[begin:])
    git(repository, "commit", "-q", "-am", "a hand-edited table")
    with pytest.raises(ValueError, match="course.grading_summary"):
        release.build(tmp_path / "out", repository)
    assert not (tmp_path / "out").exists()
