"""Course tooling: the similarity check ranks a copied submission first and ignores the starter."""

import csv
from pathlib import Path

import pytest

from course.build.markers import PYTHON_MARKERS, find_regions, make_starter, stub
from course.grade.submission import STUDENT_FILES
from course.term import similarity

# A staff tool's package, from course/requirements.txt (CI installs it; a checkout with only
# requirements.txt skips these tests and says why).
pytest.importorskip("copydetect", reason="staff tools need pip install -r course/requirements.txt")

REPO = Path(__file__).resolve().parents[2]

# A correct fill written apart from the reference, in another style: (file, its regions' code).
OTHER_FILL = {
    "trainer.py": [
        """\
            final_goal = episode_experience[-1][3]
            replay_buffer.add(np.concatenate((state, final_goal)), action,
                              env_reward_function(next_state, final_goal),
                              np.concatenate((next_state, final_goal)))
""",
        """\
            for k in np.random.randint(t, num_steps, size=num_relabeled):
                g = episode_experience[k][3]
                replay_buffer.add(np.concatenate((state, g)), action,
                                  env_reward_function(next_state, g),
                                  np.concatenate((next_state, g)))
""",
        """\
            picks = np.random.randint(0, num_steps, size=num_relabeled)
            for g in (episode_experience[k][3] for k in picks):
                r = env_reward_function(next_state, g)
                replay_buffer.add(np.concatenate((state, g)), action, r,
                                  np.concatenate((next_state, g)))
""",
    ],
    "run_episode.py": [
        """\
        q_input = torch.tensor(np.concatenate((state, goal)), dtype=torch.float32, device=device)
        with torch.no_grad():
            q_values = q_net(q_input[None])
        action = int(torch.argmax(q_values[0]))
        observation, r, terminated, truncated, info = env.step(action)
        new_state = np.array(observation["observation"], dtype=np.float32)
        episode_experience.append((state, action, float(r), new_state, goal))
        episodic_return = episodic_return + float(r)
        if info["successful_this_state"]:
            succeeded = True
        state = new_state
        if terminated or truncated:
            break
""",
    ],
}


def reference(name: str) -> str:
    """The reference solution as a student would hand it in: without the solution markers."""
    lines = (REPO / name).read_text().splitlines(keepends=True)
    return "".join(line for line in lines if line.strip() not in PYTHON_MARKERS)


def other_fill(name: str) -> str:
    source = (REPO / name).read_text()
    text = make_starter(source, name)
    regions = find_regions(source, name)
    for region, code in zip(regions, OTHER_FILL[name], strict=True):
        text = text.replace(stub(region), "".join(region.prompt) + code, 1)
    return text


def write(folder: Path, files: dict[str, str]) -> None:
    folder.mkdir(parents=True)
    for name, text in files.items():
        (folder / name).write_text(text)


@pytest.fixture
def grades(tmp_path):
    """A batch's OUT folder: the starters, the reference, a verbatim copy of it, another correct
    fill and an untouched starter."""
    diffs = tmp_path / "grades" / "diffs"
    starters = {n: make_starter((REPO / n).read_text(), n) for n in STUDENT_FILES}
    write(diffs / "_starter", starters)
    write(diffs / "alice", {n: reference(n) for n in STUDENT_FILES})
    write(diffs / "carol", {n: reference(n) for n in STUDENT_FILES})
    write(diffs / "bob", {n: other_fill(n) for n in STUDENT_FILES})
    write(diffs / "dan", starters)
    return tmp_path / "grades"


def ranked(grades: Path) -> list[dict[str, str]]:
    assert similarity.main([str(grades), "--threshold", "0"]) == 0
    with (grades / "similarity.csv").open() as file:
        return list(csv.DictReader(file))


def pair(rows: list[dict[str, str]], a: str, b: str) -> dict[str, str]:
    return next(row for row in rows if {row["student_a"], row["student_b"]} == {a, b})


def test_a_verbatim_copy_ranks_first_at_one(grades):
    first = ranked(grades)[0]
    assert {first["student_a"], first["student_b"]} == {"alice", "carol"}
    assert first["combined"] == first["trainer.py"] == first["run_episode.py"] == "1.00"


def test_two_independent_correct_fills_rank_below_the_copy(grades):
    rows = ranked(grades)
    independent = pair(rows, "alice", "bob")
    assert float(independent["combined"]) < similarity.DEFAULT_THRESHOLD
    assert rows.index(independent) > rows.index(pair(rows, "alice", "carol"))


def test_the_starter_alone_counts_as_nothing(grades):
    rows = ranked(grades)
    for other in ("alice", "bob", "carol"):
        assert float(pair(rows, "dan", other)["combined"]) == 0.0


def test_the_markdown_report_lists_the_pairs_at_the_threshold_and_its_limits(grades):
    assert similarity.main([str(grades)]) == 0
    report = (grades / "similarity.md").read_text()
    assert "| 1 | alice | carol | 1.00 |" in report and "| bob |" not in report
    assert "cannot catch" in report and "Rewritten code" in report


def test_a_folder_without_diffs_is_a_one_line_error(tmp_path, capsys):
    assert similarity.main([str(tmp_path)]) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "has no diffs/_starter/" in error
