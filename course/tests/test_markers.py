"""Course tooling: solution markers, the generated starter, and the generator's errors."""

from pathlib import Path

import pytest

from course.build import make_handout
from course.build.markers import (
    PYTHON_MARKERS,
    MarkerErrors,
    fill_regions,
    find_regions,
    make_starter,
    region_code,
    restore_regions,
    strip_instructor_text,
)
from course.grade.changes import changes_outside_regions

REPO = Path(__file__).resolve().parents[2]
STUDENT_FILES = ("trainer.py", "run_episode.py")


def read(name):
    return (REPO / name).read_bytes().decode("utf-8")


@pytest.mark.parametrize("name", STUDENT_FILES)
def test_putting_the_regions_back_into_the_starter_gives_the_source_byte_for_byte(name):
    source = read(name)
    starter = make_starter(source, name)
    assert starter != source
    assert restore_regions(starter, source, name) == source


def test_round_trip_keeps_windows_line_endings():
    source = ("def f(x):\r\n    # BEGIN SOLUTION\r\n    # BEGIN PROMPT\r\n    # TODO: double x\r\n"
              "    # END PROMPT\r\n    return 2 * x\r\n    # END SOLUTION\r\n")
    starter = make_starter(source, "f.py")
    assert starter == ("def f(x):\r\n    # TODO: double x\r\n"
                       "    raise NotImplementedError(\"f: double x\")\r\n")
    assert restore_regions(starter, source, "f.py") == source


def test_the_starter_raises_in_each_function_with_its_name_and_task():
    trainer = make_starter(read("trainer.py"), "trainer.py")
    for her_type in ("final", "future", "random"):
        assert (f'raise NotImplementedError("update_replay_buffer: relabel for her_type '
                f"'{her_type}'\")") in trainer
    episode = make_starter(read("run_episode.py"), "run_episode.py")
    assert 'raise NotImplementedError("run_episode: take one greedy step' in episode
    for text in (trainer, episode):
        assert "SOLUTION" not in text and "PROMPT" not in text
        assert "np.random.randint(t, num_steps)" not in text  # no solution line is left
        compile(text, "starter", "exec")


def test_regions_are_the_four_todos():
    functions = [region.function for name in STUDENT_FILES
                 for region in find_regions(read(name), name)]
    assert functions == ["update_replay_buffer"] * 3 + ["run_episode"]


def test_region_code_is_the_code_after_the_prompt_without_its_indentation():
    source = ("def f(x):\n    # BEGIN SOLUTION\n    # BEGIN PROMPT\n    # TODO: double x\n"
              "    # hint\n    # END PROMPT\n    if x:\n        x *= 2\n    return x\n"
              "    # END SOLUTION\n")
    assert region_code(source, find_regions(source, "f.py")[0]) == "if x:\n    x *= 2\nreturn x\n"


@pytest.mark.parametrize("name", STUDENT_FILES)
def test_filling_no_region_gives_the_source_without_its_marker_lines(name):
    source = read(name)
    unmarked = "".join(line for line in source.splitlines(keepends=True)
                       if line.strip() not in PYTHON_MARKERS)
    assert fill_regions({name: source}, {}) == {name: unmarked}


def test_a_fill_goes_under_its_prompt_indented_and_changes_no_given_code():
    source = read("run_episode.py")
    (region,) = find_regions(source, "run_episode.py")
    filled = fill_regions({"run_episode.py": source}, {region.todo: "if True:\n    pass\nbreak\n"})
    text = filled["run_episode.py"]
    indent = region.indent
    assert "".join(region.prompt) + f"{indent}if True:\n{indent}    pass\n{indent}break\n" in text
    reference = source.splitlines()[region.begin + len(region.prompt) + 3:region.end]
    assert not set(text.splitlines()) & {line for line in reference if line.strip()}
    assert changes_outside_regions(make_starter(source, "run_episode.py"), text) == []


def test_a_fill_for_a_todo_no_region_has_is_an_error_naming_the_todos():
    sources = {name: read(name) for name in STUDENT_FILES}
    with pytest.raises(ValueError, match="relabel for her_type 'final'") as raised:
        fill_regions(sources, {"relabel for her_type 'finale'": "pass\n"})
    assert "'finale'" in str(raised.value)


BODY = "    # BEGIN PROMPT\n    # TODO: do it\n    # END PROMPT\n    return 1\n"


@pytest.mark.parametrize(
    ("source", "line", "complaint"),
    [
        ("def f():\n    # BEGIN SOLUTION\n" + BODY, 2, "never closed"),
        ("def f():\n    return 1\n    # END SOLUTION\n", 3, "without a '# BEGIN SOLUTION'"),
        ("def f():\n    # BEGIN SOLUTION\n    # BEGIN SOLUTION\n" + BODY + "    # END SOLUTION\n",
         3, "nested"),
        ("def f():\n    # BEGIN SOLUTIONS\n    return 1\n", 2, "unknown marker"),
        ("def f():\n    # begin solution\n    return 1\n", 2, "unknown marker"),
        ("def f():\n    # BEGIN HIDDEN\n    return 1\n", 2, "unknown marker"),
        ("def f():\n    return 1  # BEGIN SOLUTION\n", 2, "whole line"),
        ("def f():\n    # BEGIN SOLUTION\n    return 1\n    # END SOLUTION\n", 2,
         "'# BEGIN PROMPT' block"),
        ("def f():\n    # BEGIN SOLUTION\n    # BEGIN PROMPT\n    # do it\n    # END PROMPT\n"
         "    return 1\n    # END SOLUTION\n", 4, "# TODO:"),
        ("# BEGIN SOLUTION\n" + BODY.replace("    ", "").replace("return", "x =") +
         "# END SOLUTION\n", 1, "inside a function"),
        ("def f():\n    # BEGIN SOLUTION\n" + BODY + "  # END SOLUTION\n", 7, "indented"),
    ],
    ids=["unclosed", "end_without_begin", "nested", "plural", "lower_case", "unknown_word",
         "not_own_line", "no_prompt", "prompt_without_todo", "outside_function", "indent"],
)
def test_bad_markers_are_errors_naming_file_and_line(source, line, complaint):
    with pytest.raises(MarkerErrors) as raised:
        make_starter(source, "pkg/bad.py")
    messages = [str(error) for error in raised.value.errors]
    assert any(m.startswith(f"pkg/bad.py:{line}: ") and complaint in m for m in messages), messages


def test_ordinary_comments_are_not_markers():
    source = "def f():\n    # End of the loop: begin again\n    # BEGIN\n    return 1\n"
    with pytest.raises(MarkerErrors):  # a bare "# BEGIN" looks like a marker cut short
        make_starter(source, "a.py")
    assert make_starter("def f():\n    # End of the loop\n    return 1\n", "a.py")


def test_instructor_text_is_left_out_of_markdown_and_checked():
    text = "intro\n<!-- BEGIN INSTRUCTOR -->\nsecret\n<!-- END INSTRUCTOR -->\nend\n"
    assert strip_instructor_text(text, "README.md") == "intro\nend\n"
    with pytest.raises(MarkerErrors, match="README.md:2"):
        strip_instructor_text("a\n<!-- BEGIN INSTRUCTOR -->\nb\n", "README.md")


def make_repo(folder, trainer_source):
    folder.mkdir()
    (folder / "trainer.py").write_text(trainer_source)
    (folder / "notes.md").write_text("notes\n")
    return folder


def test_generator_with_a_bad_marker_exits_1_names_the_line_and_writes_nothing(tmp_path, capsys):
    root = make_repo(tmp_path / "repo", "def f():\n    # BEGIN SOLUTION\n" + BODY)
    out = tmp_path / "dist"
    assert make_handout.main(["--root", str(root), "--out", str(out)]) == 1
    assert "trainer.py:2:" in capsys.readouterr().err
    assert not out.exists()


def test_a_failed_build_leaves_the_previous_handout_alone(tmp_path):
    good = "def f():\n    # BEGIN SOLUTION\n" + BODY + "    # END SOLUTION\n"
    root = make_repo(tmp_path / "repo", good)
    out = tmp_path / "dist"
    assert make_handout.main(["--root", str(root), "--out", str(out)]) == 0
    built = (out / "handout" / "trainer.py").read_text()
    assert 'raise NotImplementedError("f: do it")' in built
    (root / "trainer.py").write_text(good + "    # END SOLUTION\n")
    assert make_handout.main(["--root", str(root), "--out", str(out)]) == 1
    assert (out / "handout" / "trainer.py").read_text() == built
    assert sorted(p.name for p in out.iterdir()) == ["handout", "handout.zip"]
