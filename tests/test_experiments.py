"""``experiments.py``: the handout's commands, resuming, failures, bad input and the summary."""

import json
from pathlib import Path

import pytest
import torch

import experiments
import run_records
from experiments import RunResult, RunSpec
from tests.repo_copy import TINY_EXPERIMENTS, append_to, copy_repo, run_python

REPO = Path(__file__).resolve().parent.parent

# The handout's commands of each problem, with the folder each run writes.
HANDOUT = {
    "1": [("--env bit_flip --num_bits 6 --num_epochs 250 --her_type no_hindsight",
           "bit_flip_6bits_no_hindsight_seed42")],
    "3a": [("--env bit_flip --num_bits 6 --num_epochs 250 --her_type no_hindsight",
            "bit_flip_6bits_no_hindsight_seed42"),
           ("--env bit_flip --num_bits 6 --num_epochs 250 --her_type final",
            "bit_flip_6bits_final_seed42")],
    "3b": [("--env bit_flip --num_bits 15 --num_epochs 500 --her_type no_hindsight",
            "bit_flip_15bits_no_hindsight_seed42"),
           ("--env bit_flip --num_bits 15 --num_epochs 500 --her_type final",
            "bit_flip_15bits_final_seed42")],
    "3c": [("--env bit_flip --num_bits 25 --num_epochs 1000 --her_type no_hindsight",
            "bit_flip_25bits_no_hindsight_seed42"),
           ("--env bit_flip --num_bits 25 --num_epochs 1000 --her_type final",
            "bit_flip_25bits_final_seed42")],
    "3d": [("--env bit_flip --num_bits 15 --num_epochs 500 --her_type no_hindsight",
            "bit_flip_15bits_no_hindsight_seed42"),
           ("--env bit_flip --num_bits 15 --num_epochs 500 --her_type final",
            "bit_flip_15bits_final_seed42"),
           ("--env bit_flip --num_bits 15 --num_epochs 500 --her_type random",
            "bit_flip_15bits_random_seed42"),
           ("--env bit_flip --num_bits 15 --num_epochs 500 --her_type future",
            "bit_flip_15bits_future_seed42")],
    "4": [("--env sawyer_reach --num_epochs 1000 --her_type no_hindsight",
           "sawyer_reach_no_hindsight_seed42"),
          ("--env sawyer_reach --num_epochs 1000 --her_type final",
           "sawyer_reach_final_seed42")],
}

TINY = RunSpec("bit_flip", 3, 2, "final")  # a main.py run of about two seconds


def command_line(flags, run_name, seed=42, log_root="logs/experiments"):
    return (f"python main.py {flags} --random_seed {seed} --log_dir {log_root} "
            f"--run_name {run_name}")


def dry_run(capsys, *args):
    assert experiments.main([*args, "--dry_run"]) == 0
    return capsys.readouterr().out.splitlines()


@pytest.fixture
def in_repo(monkeypatch):
    monkeypatch.chdir(REPO)  # main.py is named relative to the repository in the commands


@pytest.fixture
def tiny_problem(monkeypatch):
    """Make problem "1" a list of short runs, given by the test."""
    def use(*runs):
        monkeypatch.setitem(experiments.EXPERIMENTS, "1", list(runs))
    return use


def finished_run(log_root, run, epochs_completed=None, success=1.0, status=None, **provenance):
    """A run folder as main.py leaves it, written by hand: config.json and q_network.pt.

    Made with the current student code unless ``provenance`` says otherwise.
    """
    epochs_completed = run.num_epochs if epochs_completed is None else epochs_completed
    run_dir = log_root / run.name
    run_dir.mkdir(parents=True)
    flags = {"env": run.env, "num_bits": run.num_bits, "num_epochs": run.num_epochs,
             "her_type": run.her_type, "random_seed": run.seed}
    if status is None:
        status = "complete" if epochs_completed == run.num_epochs else "interrupted"
    record = run_records.new_provenance(run.num_epochs) | {
        "status": status, "epochs_completed": epochs_completed, "ended": run_records.now()}
    (run_dir / "config.json").write_text(json.dumps(flags | {"provenance": record | provenance}))
    history = [{"epoch": e, "success_rate": success, "total_reward": -5.0}
               for e in range(epochs_completed)]
    torch.save({"q_network": {}, "flags": flags, "epochs_completed": epochs_completed,
                "history": history}, run_dir / "q_network.pt")
    return run_dir


@pytest.mark.parametrize("name", list(HANDOUT))
def test_dry_run_prints_the_handout_commands(capsys, in_repo, name):
    assert dry_run(capsys, name) == [command_line(*run) for run in HANDOUT[name]]


def test_all_lists_every_distinct_handout_run_once(capsys, in_repo):
    expected = []
    for name in ("1", "3a", "3b", "3c", "3d", "4"):
        expected += [command_line(*run) for run in HANDOUT[name]
                     if command_line(*run) not in expected]
    assert len(expected) == 10
    assert dry_run(capsys, "all") == expected
    shared_once = [command_line(*run) for run in HANDOUT["3d"]]
    assert dry_run(capsys, "3b", "3d") == shared_once


def test_seeds_add_consecutive_seeds_from_42(capsys, in_repo):
    flags, _ = HANDOUT["1"][0]
    assert dry_run(capsys, "1", "--seeds", "3", "--log_root", "out") == [
        command_line(flags, f"bit_flip_6bits_no_hindsight_seed{seed}", seed, "out")
        for seed in (42, 43, 44)]


@pytest.mark.parametrize(
    ("args", "complaint"),
    [(["5"], "NAME"), (["3e"], "NAME"), ([], "NAME"), (["1", "--workers", "0"], "--workers"),
     (["1", "--seeds", "0"], "--seeds"), (["1", "--seeds", "two"], "--seeds")],
)
def test_bad_input_exits_2_with_one_line_on_stderr(capsys, args, complaint):
    with pytest.raises(SystemExit) as exit_info:
        experiments.main(args)
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and complaint in lines[0], lines


def test_finished_run_is_skipped(tmp_path, tiny_problem, monkeypatch, capsys):
    tiny_problem(TINY)
    run_dir = finished_run(tmp_path, TINY)
    monkeypatch.setattr(experiments.subprocess, "Popen", None)  # starting a process would fail
    assert experiments.main(["1", "--log_root", str(tmp_path)]) == 0
    assert "1 finished earlier, 0 to run" in capsys.readouterr().out
    assert sorted(path.name for path in tmp_path.iterdir()) == [run_dir.name]


@pytest.mark.student_code  # trains, so it runs the students' code (tests/conftest.py)
@pytest.mark.parametrize("leftover", ["interrupted", "killed"])
def test_unfinished_run_folder_is_removed_and_rerun(tmp_path, tiny_problem, leftover):
    tiny_problem(TINY)
    if leftover == "killed":  # config.json still says running, and no checkpoint was saved
        run_dir = finished_run(tmp_path, TINY, epochs_completed=1, status="running")
        (run_dir / "q_network.pt").unlink()
    else:
        run_dir = finished_run(tmp_path, TINY, epochs_completed=1)
    (run_dir / "stale.txt").write_text("from the interrupted run")
    assert experiments.main(["1", "--log_root", str(tmp_path), "--workers", "1"]) == 0
    assert sorted(path.name for path in tmp_path.iterdir()) == [run_dir.name]  # no "_2" copy
    assert not (run_dir / "stale.txt").exists()
    checkpoint = torch.load(run_dir / "q_network.pt", weights_only=False)
    assert checkpoint["epochs_completed"] == TINY.num_epochs
    assert experiments.run_state(TINY, tmp_path) == ("done", "")


@pytest.mark.student_code  # trains, so it runs the students' code (tests/conftest.py)
def test_failing_run_is_reported_and_the_others_still_run(tmp_path, tiny_problem, capsys):
    broken = RunSpec("bit_flip", 3, 2, "last")  # main.py rejects --her_type last
    tiny_problem(broken, TINY)
    assert experiments.main(["1", "--log_root", str(tmp_path), "--workers", "1"]) == 1
    captured = capsys.readouterr()
    assert f"FAILED {broken.name}: exit status 2" in captured.err
    assert "invalid choice: 'last'" in captured.err  # the tail of main.py's stderr
    assert experiments.run_state(TINY, tmp_path) == ("done", "")
    assert "| bit_flip 3 bits, 2 epochs, final | 1 | 1 |" in captured.out


def test_folder_holding_a_finished_run_with_other_flags_is_kept(tmp_path, tiny_problem):
    tiny_problem(TINY)
    other = RunSpec(TINY.env, TINY.num_bits, TINY.num_epochs + 5, TINY.her_type)
    run_dir = finished_run(tmp_path, other)  # same folder name, more epochs
    assert experiments.main(["1", "--log_root", str(tmp_path)]) == 1
    assert torch.load(run_dir / "q_network.pt")["epochs_completed"] == other.num_epochs


def test_summary_gives_mean_and_std_over_seeds_of_the_last_50_epochs():
    def result(seed, success, wall):
        history = [{"epoch": e, "success_rate": 0.0, "total_reward": -96.0} for e in range(10)]
        history += [{"epoch": e, "success_rate": success, "total_reward": -40.0 * success}
                    for e in range(10, 60)]
        return RunResult(RunSpec("bit_flip", 6, 250, "final", seed), "done", wall,
                         history=history)

    table = experiments.summary_table([result(43, 0.5, 30.0), result(42, 1.0, 10.0)])
    row = table.splitlines()[2]
    assert row == ("| bit_flip 6 bits, 250 epochs, final | 3a | 2 | 0.750 ± 0.250 "
                   "| -30.0 ± 10.0 | 10, never | 20 ± 10 |")


@pytest.mark.student_code  # trains, so it runs the students' code (tests/conftest.py)
@pytest.mark.parametrize(
    ("provenance", "why"),
    [({"student_code": {"trainer.py": "0" * 16, "run_episode.py": "0" * 16}},
      "made with another trainer.py and run_episode.py"),
     ({"status": "crashed", "epochs_completed": 1, "error": "ValueError: boom"},
      "crashed at epoch 1 of 2 (ValueError: boom)")],
    ids=["stale", "crashed"],
)
def test_stale_or_crashed_run_is_rerun_with_one_line_saying_why(tmp_path, tiny_problem, capsys,
                                                                provenance, why):
    tiny_problem(TINY)
    run_dir = finished_run(tmp_path, TINY, **provenance)
    (run_dir / "old.txt").write_text("from the old run")
    assert experiments.main(["1", "--log_root", str(tmp_path), "--workers", "1"]) == 0
    assert f"rerunning {TINY.name}: {why}\n" in capsys.readouterr().out
    assert sorted(path.name for path in tmp_path.iterdir()) == [run_dir.name]
    assert not (run_dir / "old.txt").exists()
    assert experiments.run_state(TINY, tmp_path) == ("done", "")


@pytest.mark.student_code  # trains, so it runs the students' code (tests/conftest.py)
def test_force_reruns_a_run_that_is_done(tmp_path, tiny_problem, capsys):
    tiny_problem(TINY)
    run_dir = finished_run(tmp_path, TINY)
    (run_dir / "old.txt").write_text("from the old run")
    assert experiments.main(["1", "--log_root", str(tmp_path), "--force"]) == 0
    assert f"rerunning {TINY.name}: --force" in capsys.readouterr().out
    assert not (run_dir / "old.txt").exists()


def test_status_prints_each_runs_state_and_runs_nothing(tmp_path, tiny_problem, monkeypatch,
                                                         capsys):
    runs = [RunSpec("bit_flip", 3, 2, her_type) for her_type in HER_TYPES_OF_STATUS]
    tiny_problem(*runs)
    finished_run(tmp_path, runs[0])
    finished_run(tmp_path, runs[1], student_code={"trainer.py": "0" * 16})
    finished_run(tmp_path, runs[2], status="crashed", epochs_completed=1, error="KeyError: 3")
    monkeypatch.setattr(experiments.subprocess, "Popen", None)  # starting a process would fail
    assert experiments.main(["1", "--log_root", str(tmp_path), "--status"]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    assert [row.split(" | ")[3] for row in rows] == ["done", "stale", "crashed", "missing"]
    assert "made with another trainer.py" in rows[1] and "KeyError: 3" in rows[2]


HER_TYPES_OF_STATUS = ("no_hindsight", "final", "random", "future")


def test_check_runs_the_self_check_on_the_log_root_and_fails_with_it(tmp_path, tiny_problem,
                                                                      monkeypatch):
    import check_results

    tiny_problem(TINY)
    finished_run(tmp_path, TINY)
    calls = []
    monkeypatch.setattr(check_results, "main", lambda argv: calls.append(argv) or 1)
    assert experiments.main(["1", "--log_root", str(tmp_path), "--check"]) == 1
    assert calls == [[str(tmp_path)]]


@pytest.mark.student_code  # trains, so it runs the students' code (tests/conftest.py)
def test_run_is_rerun_after_a_student_file_changes_but_not_after_a_comment(tmp_path):
    repo = copy_repo(tmp_path / "repo")
    name = RunSpec("bit_flip", 3, 2, "final").name
    first = run_python(repo, "-c", TINY_EXPERIMENTS)
    assert first.returncode == 0, first.stderr
    append_to(repo / "trainer.py", "# a comment\n")
    unchanged = run_python(repo, "-c", TINY_EXPERIMENTS)
    assert "1 finished earlier, 0 to run" in unchanged.stdout
    append_to(repo / "trainer.py", "import math\n")
    changed = run_python(repo, "-c", TINY_EXPERIMENTS)
    assert changed.returncode == 0, changed.stderr
    assert f"rerunning {name}: made with another trainer.py\n" in changed.stdout
    assert [path.name for path in (repo / "logs" / "experiments").iterdir()] == [name]
    config = json.loads((repo / "logs" / "experiments" / name / "config.json").read_text())
    assert config["provenance"]["student_code"] == run_records.student_code_hashes(repo)


BROKEN_RUN_EPISODE = """
def run_episode(env, q_net, steps_per_episode):
    raise NotImplementedError
"""
DOUBLED_RETURN = """
_run_episode_as_written = run_episode


def run_episode(env, q_net, steps_per_episode):
    experience, episodic_return, succeeded = _run_episode_as_written(env, q_net,
                                                                     steps_per_episode)
    return experience, 2 * episodic_return, succeeded
"""


@pytest.mark.student_code  # trains, so it runs the students' code (tests/conftest.py)
def test_fixing_a_bug_and_rerunning_needs_no_deleting_by_hand(tmp_path):
    repo = copy_repo(tmp_path / "repo")
    runs = repo / "logs" / "experiments"
    name = RunSpec("bit_flip", 3, 2, "final").name
    # The student's own run_episode.py, whatever its fill, with a bug added at its end.
    good = (repo / "run_episode.py").read_text()
    append_to(repo / "run_episode.py", BROKEN_RUN_EPISODE)
    broken = run_python(repo, "-c", TINY_EXPERIMENTS)
    assert broken.returncode == 1 and f"FAILED {name}" in broken.stderr
    assert list(runs.iterdir()) == []  # the failed run left its name free
    (repo / "run_episode.py").write_text(good)
    append_to(repo / "run_episode.py", DOUBLED_RETURN)  # runs, with a wrong return
    buggy = run_python(repo, "-c", TINY_EXPERIMENTS)
    assert buggy.returncode == 0, buggy.stderr
    (repo / "run_episode.py").write_text(good)
    fixed = run_python(repo, "-c", TINY_EXPERIMENTS)
    assert fixed.returncode == 0, fixed.stderr
    assert f"rerunning {name}: made with another run_episode.py" in fixed.stdout
    assert [path.name for path in runs.iterdir()] == [name]
    plotted = run_python(repo, "plot_results.py", "--out", str(tmp_path / "figures"))
    assert plotted.returncode == 0, plotted.stderr
    assert "left out" not in plotted.stderr
