"""``experiments.py``: the handout's commands, resuming, failures, bad input and the summary."""

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from torch.utils.tensorboard import SummaryWriter

import config
import experiments
import run_records
from experiments import RunResult, RunSpec
from run_metrics import REWARD_TAG, SUCCESS_TAG, run_metrics
from tests.repo_copy import TINY_EXPERIMENTS, append_to, copy_repo, run_python

slow = pytest.mark.slow  # trains or runs main.py: more than a few seconds

REPO = Path(__file__).resolve().parent.parent



def handout_command(run, log_root="logs/experiments"):
    """The main.py command of ``run``: its flags, then its seed, log root and folder name."""
    return command_line(" ".join(run.flags()), run.name, run.seed, log_root)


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
    """A run folder as main.py leaves it, written by hand: config.json, the scalars and
    q_network.pt.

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
    writer = SummaryWriter(log_dir=str(run_dir))
    for stats in history:
        writer.add_scalar(SUCCESS_TAG, stats["success_rate"], stats["epoch"])
        writer.add_scalar(REWARD_TAG, stats["total_reward"], stats["epoch"])
    writer.close()
    return run_dir


@pytest.mark.parametrize("name", list(experiments.EXPERIMENTS))
def test_dry_run_prints_the_main_py_command_of_each_run_of_the_problem(capsys, in_repo, name):
    lines = dry_run(capsys, name)
    runs = experiments.EXPERIMENTS[name]
    assert lines == [handout_command(run) for run in runs]
    for line, run in zip(lines, runs, strict=True):
        settings = config.parse_config(line.split()[2:])  # what main.py makes of the command
        num_bits = settings.num_bits if settings.env == "bit_flip" else None
        assert (settings.env, num_bits, settings.num_epochs, settings.her_type) == (
            run.env, run.num_bits, run.num_epochs, run.her_type)
        assert settings.run_name == replace(settings, run_name=None).run_name_or_default()


def test_all_lists_every_distinct_handout_run_once(capsys, in_repo):
    expected = []
    for runs in experiments.EXPERIMENTS.values():
        expected += [handout_command(run) for run in runs if handout_command(run) not in expected]
    assert dry_run(capsys, "all") == expected
    assert len(expected) < sum(len(runs) for runs in experiments.EXPERIMENTS.values())
    shared_once = [handout_command(run) for run in experiments.EXPERIMENTS["3d"]]
    assert dry_run(capsys, "3b", "3d") == shared_once


def test_seeds_add_consecutive_seeds_from_42(capsys, in_repo):
    (first,) = experiments.EXPERIMENTS["1"]
    assert dry_run(capsys, "1", "--seeds", "3", "--log_root", "out") == [
        handout_command(replace(first, seed=seed), "out") for seed in (42, 43, 44)]
    assert [replace(first, seed=seed).name for seed in (42, 43, 44)] == [
        f"bit_flip_6bits_no_hindsight_seed{seed}" for seed in (42, 43, 44)]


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


@slow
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


@slow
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
        metrics = run_metrics([0.0] * 10 + [success] * 50, [-96.0] * 10 + [-40.0 * success] * 50)
        return RunResult(RunSpec("bit_flip", 6, 250, "final", seed), "done", wall,
                         metrics=metrics)

    table = experiments.summary_table([result(43, 0.5, 30.0), result(42, 1.0, 10.0)])
    row = table.splitlines()[2]
    # Seed 42's 50-epoch mean first reaches 0.9 at epoch 54, as check_results.py counts it.
    assert row == ("| bit_flip 6 bits, 250 epochs, final | 3a | 2 | 0.750 ± 0.250 "
                   "| -30.0 ± 10.0 | 54, never | 20 ± 10 |")


def test_summary_headings_name_the_definitions_of_its_numbers():
    heading = experiments.summary_table([]).splitlines()[0]
    assert "success, mean of last 50 epochs" in heading
    assert "first epoch whose 50-epoch mean success ≥ 0.9" in heading


def test_summary_of_a_finished_run_reads_its_logged_scalars(tmp_path, tiny_problem,
                                                             monkeypatch, capsys):
    tiny_problem(TINY)
    finished_run(tmp_path, TINY, success=0.5)
    monkeypatch.setattr(experiments.subprocess, "Popen", None)  # starting a process would fail
    assert experiments.main(["1", "--log_root", str(tmp_path)]) == 0
    assert "| bit_flip 3 bits, 2 epochs, final | 1 | 1 | 0.500 | -5.0 | never |" in (
        capsys.readouterr().out)


@slow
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


@slow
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
                                                                      capfd):
    tiny_problem(TINY)  # not a handout run: the self-check finds nothing to check
    finished_run(tmp_path, TINY)
    assert experiments.main(["1", "--log_root", str(tmp_path), "--check"]) == 1
    assert f"check_results.py: error: no handout run found in {tmp_path}" in capfd.readouterr().err


@slow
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


@slow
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
