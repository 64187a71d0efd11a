"""``run_metrics.py``: the three numbers of a run, and which run folders are used."""

import json

import pytest
from torch.utils.tensorboard import SummaryWriter

import run_metrics
import run_records
from run_metrics import (
    REWARD_TAG,
    SUCCESS_TAG,
    RunMetrics,
    choose_runs,
    first_epoch_running_mean_reaches,
    metrics_of_folder,
    other_flags,
)


def test_first_epoch_is_the_end_of_the_first_50_epoch_window_averaging_0_9():
    # 45 of the 50 epochs 40..89 at 1.0 is a mean of exactly 0.9, first reached at epoch 84.
    assert first_epoch_running_mean_reaches([0.0] * 40 + [1.0] * 80) == 84


def test_first_epoch_is_never_before_a_full_window():
    assert first_epoch_running_mean_reaches([1.0] * 60) == 49
    assert first_epoch_running_mean_reaches([1.0] * 49) is None


def test_one_epoch_at_0_9_is_not_enough():
    assert first_epoch_running_mean_reaches([0.0] * 100 + [1.0] + [0.0] * 100) is None


def test_success_and_reward_average_the_last_50_epochs():
    metrics = run_metrics.run_metrics([0.0] * 70 + [0.5] * 50, [-9.0] * 70 + [-3.0] * 50)
    assert (metrics.success, metrics.reward) == (0.5, -3.0)


def test_a_run_shorter_than_50_epochs_averages_all_of_them():
    metrics = run_metrics.run_metrics([0.0, 1.0], [-4.0, -2.0])
    assert metrics == RunMetrics(success=0.5, reward=-3.0, first_090=None)


def test_no_epochs_is_an_error():
    with pytest.raises(ValueError, match="no epochs logged"):
        run_metrics.run_metrics([], [])


def write_run(root, name, success, reward, seed=42, started="2026-01-01T00:00:00+00:00",
              flags=None, **provenance):
    """A run folder like main.py's, completed with the current student code unless
    ``provenance`` says otherwise; ``success`` and ``reward`` are logged in the order given
    as ``(epoch, value)`` pairs."""
    run_dir = root / name
    run_dir.mkdir(parents=True)
    record = run_records.new_provenance(len(success)) | {
        "status": "complete", "epochs_completed": len(success), "started": started}
    config = {"env": "bit_flip", "num_bits": 4, "num_epochs": len(success), "her_type": "final",
              "random_seed": seed} | (flags or {}) | {"provenance": record | provenance}
    (run_dir / "config.json").write_text(json.dumps(config))
    writer = SummaryWriter(log_dir=str(run_dir))
    for (epoch, s), (_, r) in zip(success, reward, strict=True):
        writer.add_scalar(SUCCESS_TAG, s, epoch)
        writer.add_scalar(REWARD_TAG, r, epoch)
    writer.close()
    return run_dir


def test_metrics_of_a_folder_read_its_scalars_in_epoch_order(tmp_path):
    # Logged out of order: the last 50 epochs are 10..59, whatever order they were written in.
    success = [(e, 1.0 if e >= 10 else 0.0) for e in reversed(range(60))]
    reward = [(e, -1.0 if e >= 10 else -9.0) for e in reversed(range(60))]
    metrics = metrics_of_folder(write_run(tmp_path, "run", success, reward))
    assert metrics == RunMetrics(success=1.0, reward=-1.0, first_090=54)


def test_folder_without_scalars_is_a_one_line_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no eval_metrics/success_rate"):
        metrics_of_folder(tmp_path / "empty")


def test_other_flags_are_the_settings_changed_from_the_defaults():
    config = {"env": "sawyer_reach", "num_bits": 6, "num_epochs": 1000, "her_type": "final",
              "lr": 0.01, "batch_size": 128, "random_seed": 7, "log_dir": "elsewhere"}
    assert other_flags(config) == ["lr=0.01"]


def test_newest_run_of_a_configuration_and_seed_is_chosen(tmp_path):
    curve = [(0, 1.0)]
    old = write_run(tmp_path, "old", curve, curve, started="2026-01-01T10:00:00+00:00")
    new = write_run(tmp_path, "new", curve, curve, started="2026-01-01T11:00:00+00:00")
    chosen, left_out = choose_runs([old, new])
    assert [run.path for run in chosen] == [new]
    assert [run.path for run in left_out] == [old]


def test_runs_of_other_seeds_or_flags_are_all_chosen(tmp_path):
    curve = [(0, 1.0)]
    paths = [write_run(tmp_path, "a", curve, curve),
             write_run(tmp_path, "b", curve, curve, seed=43),
             write_run(tmp_path, "c", curve, curve, flags={"lr": 0.01})]
    chosen, left_out = choose_runs(paths)
    assert [run.path for run in chosen] == paths and left_out == []


def test_run_made_with_other_student_code_is_left_out_unless_any_code(tmp_path):
    curve = [(0, 1.0)]
    stale = write_run(tmp_path, "stale", curve, curve, student_code={"trainer.py": "0" * 16})
    chosen, left_out = choose_runs([stale])
    assert chosen == [] and left_out[0].reason.startswith("made with another trainer.py")
    assert [run.path for run in choose_runs([stale], any_code=True)[0]] == [stale]
