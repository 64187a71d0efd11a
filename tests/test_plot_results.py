"""``plot_results.py`` on small run folders written here with TensorBoard's own writer."""

import itertools
import json

import numpy as np
import pytest
from matplotlib.text import Text
from torch.utils.tensorboard import SummaryWriter

import plot_results
import run_records
from plot_results import collect_runs, group_runs, optimal_total_reward, plot_problem

SUCCESS = "eval_metrics/success_rate"
REWARD = "eval_metrics/total_reward"


def write_run(root, name, *, env="bit_flip", num_bits=4, num_epochs=5, her_type="final",
              seed=42, success=None, reward=None, started="2026-01-01T00:00:00+00:00",
              flags=None, **provenance):
    """A run folder like main.py's: config.json and an event file with the two eval tags.

    The run completed with the current student code unless ``provenance`` says otherwise.
    """
    run_dir = root / name
    run_dir.mkdir(parents=True)
    steps = num_bits if env == "bit_flip" else 50
    config = {"env": env, "num_bits": num_bits, "num_epochs": num_epochs, "her_type": her_type,
              "random_seed": seed, "num_episodes": 16, "steps_per_episode": steps} | (flags or {})
    record = run_records.new_provenance(num_epochs) | {
        "status": "complete", "epochs_completed": num_epochs, "started": started}
    config["provenance"] = record | provenance
    (run_dir / "config.json").write_text(json.dumps(config))
    rng = np.random.default_rng(seed)
    success = rng.uniform(0, 1, num_epochs) if success is None else success
    reward = rng.uniform(-16 * steps, 0, len(success)) if reward is None else reward
    writer = SummaryWriter(log_dir=str(run_dir))
    for epoch, (s, r) in enumerate(zip(success, reward, strict=True)):
        writer.add_scalar(SUCCESS, s, epoch)
        writer.add_scalar(REWARD, r, epoch)
    writer.close()
    return run_dir


@pytest.fixture
def runs_root(tmp_path):
    """Two problems: 4 bits (no HER and final, two seeds each) and Sawyer (final, one seed)."""
    root = tmp_path / "logs"
    for her_type, seed in itertools.product(("no_hindsight", "final"), (42, 43)):
        write_run(root, f"bit_flip_4bits_{her_type}_seed{seed}", her_type=her_type, seed=seed)
    write_run(root, "sawyer_reach_final_seed42", env="sawyer_reach", num_epochs=3)
    return root


def curve_lines(ax):
    return [line for line in ax.get_lines() if line.get_gid() != "reference"]


def test_writes_one_png_and_one_pdf_per_problem(runs_root, tmp_path, capsys):
    out = tmp_path / "figures"
    assert plot_results.main(["--log_root", str(runs_root), "--out", str(out)]) == 0
    names = {path.name for path in out.iterdir()}
    assert names == {"bit_flip_4bits_5epochs.png", "bit_flip_4bits_5epochs.pdf",
                     "sawyer_reach_3epochs.png", "sawyer_reach_3epochs.pdf"}
    for path in out.iterdir():
        magic = b"\x89PNG" if path.suffix == ".png" else b"%PDF"
        assert path.read_bytes().startswith(magic)
    assert sorted(capsys.readouterr().out.split()) == sorted(str(out / name) for name in names)


def test_draws_one_curve_per_her_type_in_both_panels(runs_root):
    problems = group_runs(collect_runs([str(runs_root)]))
    bit_flip, sawyer = problems.values()
    figure, _ = plot_problem(("bit_flip", 4, 5), bit_flip)
    for ax in figure.axes:
        assert [line.get_gid() for line in curve_lines(ax)] == ["no_hindsight", "final"]
    figure, _ = plot_problem(("sawyer_reach", None, 3), sawyer)
    for ax in figure.axes:
        assert [line.get_gid() for line in curve_lines(ax)] == ["final"]


def test_curve_is_the_mean_over_seeds_and_the_band_their_range(tmp_path):
    first = write_run(tmp_path, "a", seed=42, success=[0.0, 0.5, 1.0], reward=[-64, -40, -8],
                      num_epochs=3)
    second = write_run(tmp_path, "b", seed=43, success=[0.25, 0.25, 0.5],
                       reward=[-60, -20, -10], num_epochs=3)
    runs = collect_runs([str(first), str(second)])
    figure, curves = plot_problem(("bit_flip", 4, 3), group_runs(runs)[("bit_flip", 4, 3)])
    success_ax, reward_ax = figure.axes[:2]
    np.testing.assert_allclose(curve_lines(success_ax)[0].get_ydata(), [0.125, 0.375, 0.75])
    np.testing.assert_allclose(curve_lines(reward_ax)[0].get_ydata(), [-62, -30, -9])
    band = curves[SUCCESS]["final"]
    np.testing.assert_allclose(band.low, [0.0, 0.25, 0.5])
    np.testing.assert_allclose(band.high, [0.25, 0.5, 1.0])
    assert band.num_runs == 2


def test_seeds_are_averaged_over_the_epochs_all_of_them_logged(tmp_path):
    full = write_run(tmp_path, "a", seed=42, num_epochs=4, success=[0.0, 0.5, 1.0, 1.0])
    short = write_run(tmp_path, "b", seed=43, num_epochs=4, success=[1.0, 0.5])  # interrupted
    runs = group_runs(collect_runs([str(full), str(short)]))[("bit_flip", 4, 4)]
    _, curves = plot_problem(("bit_flip", 4, 4), runs)
    np.testing.assert_array_equal(curves[SUCCESS]["final"].epochs, [0, 1])
    np.testing.assert_allclose(curves[SUCCESS]["final"].mean, [0.5, 0.5])


def test_bit_flip_reward_panel_shows_the_optimal_total_and_the_failure_floor(runs_root):
    problems = group_runs(collect_runs([str(runs_root)]))
    figure, _ = plot_problem(("bit_flip", 4, 5), problems[("bit_flip", 4, 5)])
    success_ax, reward_ax = figure.axes[:2]
    levels = [line.get_ydata()[0] for line in reward_ax.get_lines()
              if line.get_gid() == "reference"]
    assert levels == pytest.approx([optimal_total_reward(4), -16 * 4])
    assert not [line for line in success_ax.get_lines() if line.get_gid() == "reference"]
    figure, _ = plot_problem(("sawyer_reach", None, 3), problems[("sawyer_reach", None, 3)])
    assert not [line for ax in figure.axes for line in ax.get_lines()
                if line.get_gid() == "reference"]


@pytest.mark.parametrize("num_bits", [1, 4, 6])
def test_optimal_total_is_the_mean_over_every_start_and_goal(num_bits):
    # Every (start, goal) pair with goal != start is equally likely; the optimal episode
    # returns -(wrong bits - 1).
    returns = [-(bin(start ^ goal).count("1") - 1) for start in range(2**num_bits)
               for goal in range(2**num_bits) if goal != start]
    assert optimal_total_reward(num_bits) == pytest.approx(16 * np.mean(returns))


def test_optimal_totals_match_the_expected_results():
    assert optimal_total_reward(15) == pytest.approx(-104.0, abs=0.01)
    assert optimal_total_reward(25) == pytest.approx(-184.0, abs=0.01)
    # The expected results say -32.5 for 6 bits: the optimum of the 2021 environment, which also
    # drew goal == start (best return -1), is -16 * (n/2 - 1 + 2 * 2^-n). Ours never does.
    assert -16 * (6 / 2 - 1 + 2 * 2**-6) == -32.5
    assert optimal_total_reward(6) == pytest.approx(-32.76, abs=0.01)


def test_all_text_is_at_least_10_points_and_inside_the_figure(tmp_path):
    for her_type in ("no_hindsight", "final", "random", "future"):
        for seed in (42, 43):
            write_run(tmp_path, f"{her_type}_{seed}", num_bits=15, her_type=her_type, seed=seed)
    problems = group_runs(collect_runs([str(tmp_path)]))
    figure, _ = plot_problem(("bit_flip", 15, 5), problems[("bit_flip", 15, 5)], window=10)
    figure.canvas.draw()  # lays out the figure and creates the tick labels
    texts = [text for text in figure.findobj(Text) if text.get_text() and text.get_visible()]
    assert len(texts) > 10
    assert min(text.get_fontsize() for text in texts) >= 10
    drawn, page = figure.get_tightbbox(), figure.bbox_inches  # in inches
    assert drawn.x0 >= page.x0 and drawn.y0 >= page.y0
    assert drawn.x1 <= page.x1 and drawn.y1 <= page.y1


def test_explicit_run_folders_plot_only_those_runs(runs_root, tmp_path):
    out = tmp_path / "figures"
    chosen = [str(runs_root / "bit_flip_4bits_final_seed42"),
              str(runs_root / "bit_flip_4bits_final_seed43")]
    assert plot_results.main(["--runs", *chosen, "--out", str(out)]) == 0
    assert {path.name for path in out.iterdir()} == {"bit_flip_4bits_5epochs.png",
                                                     "bit_flip_4bits_5epochs.pdf"}
    runs = group_runs(collect_runs(chosen))
    assert {her: len(r) for her, r in runs[("bit_flip", 4, 5)].items()} == {"final": 2}


def test_run_without_scalars_below_a_folder_is_skipped_with_a_warning(runs_root, capsys):
    (runs_root / "stopped_early").mkdir()
    record = run_records.new_provenance(5) | {"status": "complete", "epochs_completed": 5}
    (runs_root / "stopped_early" / "config.json").write_text(json.dumps(
        {"env": "bit_flip", "num_bits": 4, "num_epochs": 5, "her_type": "final",
         "random_seed": 7, "provenance": record}))
    runs = collect_runs([str(runs_root)])
    assert len(runs) == 5
    assert "stopped_early" in capsys.readouterr().err


@pytest.mark.parametrize("make", ["missing", "empty", "not_a_run"])
def test_bad_folder_exits_2_with_one_line_on_stderr(tmp_path, capsys, make):
    folder = tmp_path / "logs"
    if make != "missing":
        folder.mkdir()
    if make == "not_a_run":
        record = run_records.new_provenance(5) | {"status": "complete", "epochs_completed": 5}
        (folder / "config.json").write_text(json.dumps({"env": "bit_flip", "provenance": record}))
    with pytest.raises(SystemExit) as exit_info:
        plot_results.main(["--runs", str(folder), "--out", str(tmp_path / "figures")])
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("plot_results.py: error:"), lines
    assert not (tmp_path / "figures").exists()


def test_two_runs_of_one_seed_are_plotted_once_the_newest(tmp_path, capsys):
    old = write_run(tmp_path, "bit_flip_4bits_final_seed42", success=[0.0] * 5,
                    started="2026-01-01T10:00:00+00:00")
    new = write_run(tmp_path, "bit_flip_4bits_final_seed42_2", success=[1.0] * 5,
                    started="2026-01-01T11:00:00+00:00")
    runs = collect_runs([str(tmp_path)])
    assert [run.path for run in runs] == [new]
    assert f"left out {old}: an older run of the same configuration and seed as {new}" in (
        capsys.readouterr().err)
    _, curves = plot_problem(("bit_flip", 4, 5), group_runs(runs)[("bit_flip", 4, 5)])
    assert curves[SUCCESS]["final"].num_runs == 1


@pytest.mark.parametrize(
    ("provenance", "reason"),
    [({"student_code": run_records.student_code_hashes() | {"trainer.py": "0" * 16}},
      "made with another trainer.py"),
     ({"status": "crashed", "epochs_completed": 2, "error": "IndexError: list index out of range"},
      "crashed at epoch 2 of 5 (IndexError: list index out of range)"),
     ({"status": "interrupted", "epochs_completed": 3}, "interrupted at epoch 3 of 5")],
    ids=["stale", "crashed", "interrupted"],
)
def test_runs_not_complete_with_the_current_code_are_left_out_with_the_reason(
        tmp_path, capsys, provenance, reason):
    kept = write_run(tmp_path, "bit_flip_4bits_final_seed42")
    dropped = write_run(tmp_path, "bit_flip_4bits_final_seed43", seed=43, **provenance)
    assert [run.path for run in collect_runs([str(tmp_path)])] == [kept]
    assert f"left out {dropped}: {reason}\n" in capsys.readouterr().err


def test_any_code_plots_the_newest_stale_run_of_a_seed(tmp_path):
    write_run(tmp_path, "a", student_code={"trainer.py": "0" * 16},
              started="2026-01-01T10:00:00+00:00")
    newer = write_run(tmp_path, "b", student_code={"trainer.py": "1" * 16},
                      started="2026-01-01T11:00:00+00:00")
    with pytest.raises(plot_results.PlotError, match="--any_code"):
        collect_runs([str(tmp_path)])
    assert [run.path for run in collect_runs([str(tmp_path)], any_code=True)] == [newer]


def test_runs_with_other_flags_are_their_own_curve(tmp_path):
    write_run(tmp_path, "a")
    write_run(tmp_path, "b", flags={"lr": 0.01})  # the same seed, another configuration
    runs = group_runs(collect_runs([str(tmp_path)]))[("bit_flip", 4, 5)]
    assert {curve: len(r) for curve, r in runs.items()} == {"final": 1, "final, lr=0.01": 1}


def test_without_arguments_finds_the_runs_of_main_and_of_experiments(tmp_path, monkeypatch):
    write_run(tmp_path / "logs", "bit_flip_4bits_final_seed42")
    write_run(tmp_path / "logs" / "experiments", "bit_flip_4bits_no_hindsight_seed42",
              her_type="no_hindsight")
    monkeypatch.chdir(tmp_path)
    assert plot_results.main([]) == 0
    runs = group_runs(collect_runs(["logs"]))[("bit_flip", 4, 5)]
    assert list(runs) == ["no_hindsight", "final"]
    assert (tmp_path / "report" / "bit_flip_4bits_5epochs.pdf").is_file()


def test_figure_of_a_setting_outside_the_handout_says_so_in_its_title(runs_root):
    problems = group_runs(collect_runs([str(runs_root)]))
    figure, _ = plot_problem(("bit_flip", 4, 5), problems[("bit_flip", 4, 5)])
    assert figure.get_suptitle().splitlines()[0] == (
        "Bit flipping, 4 bits, 5 epochs (no handout problem)")


def test_figure_of_a_handout_setting_names_its_problems():
    assert plot_results.problem_title(("bit_flip", 6, 250)) == (
        "Bit flipping, 6 bits, 250 epochs (problems 1, 3a)")


def test_missing_run_folder_points_at_the_one_experiments_wrote(tmp_path, monkeypatch, capsys):
    write_run(tmp_path / "logs" / "experiments", "bit_flip_4bits_final_seed42")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit):
        plot_results.main(["--runs", "logs/bit_flip_4bits_final_seed42"])
    assert ("did you mean logs/experiments/bit_flip_4bits_final_seed42?"
            in capsys.readouterr().err)
