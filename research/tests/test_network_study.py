"""network_study.py: when a run reaches 0.9, the zero-shot evaluation, the table and figure."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn

from research import network_study
from research.network_study import (
    best_window_mean,
    random_goal_distances,
    zero_shot_rates,
)

pytestmark = pytest.mark.slow  # trains networks: seconds each

REPO = Path(__file__).resolve().parents[2]


def test_best_window_mean_uses_the_whole_run_when_it_is_shorter_than_the_window():
    assert best_window_mean([0.0, 1.0, 1.0, 0.5], window=2) == 1.0
    assert best_window_mean([0.0, 1.0], window=50) == 0.5


def test_random_goal_distances_are_those_of_the_env_never_zero():
    generator = torch.Generator().manual_seed(0)
    distances = random_goal_distances(4, 20000, generator)
    assert distances.min() >= 1 and distances.max() <= 4
    # Binomial(4, 1/2) without 0: P(d = 2) = (6/16) / (15/16) = 0.4.
    assert (distances == 2).float().mean().item() == pytest.approx(0.4, abs=0.015)


class PerfectQNetwork(nn.Module):
    def forward(self, state_and_goal):
        state, goal = state_and_goal.chunk(2, dim=1)
        return (state != goal).float()


class FlipFirstBit(nn.Module):
    def forward(self, state_and_goal):
        q_values = torch.zeros(state_and_goal.shape[0], state_and_goal.shape[1] // 2)
        q_values[:, 0] = 1.0
        return q_values


def test_zero_shot_rates_of_the_optimal_policy_are_one_at_every_distance_that_fits():
    rates = zero_shot_rates(PerfectQNetwork(), 30, [1, 10, 100], episodes=20)
    assert rates == {"random": 1.0, "1": 1.0, "10": 1.0}


def test_zero_shot_rates_of_a_policy_that_flips_one_bit_are_low():
    rates = zero_shot_rates(FlipFirstBit(), 10, [1, 2], episodes=200)
    assert rates["2"] == 0.0 and 0.0 < rates["1"] < 0.25 and rates["random"] < 0.1


def dqn_row(**changes):
    row = {"study": "dqn", "num_bits": 100, "q_network": "bitwise", "hidden_dim": 64,
           "her_type": "future", "seed": 42, "num_epochs": 100, "extra_flags": [],
           "epochs_to_090": 60, "seconds_to_090": 75.4, "wall_s": 110.0,
           "final_success": 0.97, "best_window_success": 0.98, "load_average": [0.2, 0.3]}
    return row | changes


def test_the_table_has_one_row_per_run_and_the_total_wall_time():
    text = network_study.table([dqn_row(), dqn_row(seed=43, epochs_to_090=None,
                                                   seconds_to_090=None, wall_s=90.0)])
    rows = [line for line in text.splitlines() if line.startswith("| dqn")]
    assert rows[0] == ("| dqn | 100 | bitwise | 64 | future | 42 | 100 epochs | 60 epochs "
                       "(2,400 grad steps) | 75 | 0.98 | 0.97 | 0.2/0.3 |")
    assert "| never |  |" in rows[1]
    assert text.endswith("2 runs, 200 s of wall time in all.")


def test_the_figure_has_a_panel_per_network_and_a_line_per_training_size_and_goal_kind():
    rows = [{"q_network": q, "train_bits": t, "num_bits": n,
             "success": {"random": 1.0, "1": 0.5 if q == "b" else 0.25}}
            for q in ("a", "b") for t in (5, 20) for n in (10, 100)]
    figure = network_study.plot_zero_shot(rows)
    assert len(figure.axes) == 2
    lines = {line.get_gid(): line for line in figure.axes[1].get_lines()}
    assert set(lines) == {"b_5_random", "b_5_1", "b_20_random", "b_20_1"}
    assert list(lines["b_20_1"].get_ydata()) == [0.5, 0.5]


def test_a_cell_run_again_is_found_as_its_newest_result(tmp_path):
    results = tmp_path / "results.jsonl"
    network_study.append_result(dqn_row(wall_s=300.0), results)
    network_study.append_result(dqn_row(seed=43), results)
    network_study.append_result(dqn_row(wall_s=100.0), results)
    found = network_study.find_result({"num_bits": 100, "seed": 42}, results)
    assert found is not None and found["wall_s"] == 100.0


def test_the_scaling_study_has_one_cell_per_size_network_and_her_type_cheapest_first():
    cells = network_study.scaling_cells([10, 1000], ["mlp", "bitwise_no_summary"],
                                        ["no_hindsight", "future"])
    assert len(cells) == 8
    assert len({(c["num_bits"], c["q_network"], c["her_type"]) for c in cells}) == 8
    costs = [c["num_bits"] * c["num_epochs"] for c in cells]
    assert costs == sorted(costs)
    assert all(c["extra_flags"] == ["--buffer_size", "300000"] for c in cells
               if c["num_bits"] == 1000)


def test_the_scaling_table_says_when_each_cell_reached_09_and_which_were_not_run():
    rows = [dqn_row(num_bits=100, q_network="bitwise_no_summary", her_type="future"),
            dqn_row(num_bits=100, q_network="bitwise_no_summary", her_type="no_hindsight",
                    epochs_to_090=None, seconds_to_090=None, final_success=0.0)]
    line = next(line for line in network_study.scaling_table(rows).splitlines()
                if line.startswith("| 100 |"))
    assert line == ("| 100 | bitwise_no_summary | 100 epochs | 0.00 / never | not run | "
                    "0.97 / epoch 60, 75 s |")


def test_the_scaling_figure_is_drawn_from_every_recorded_cell_not_only_those_just_run(tmp_path):
    results = tmp_path / "results.jsonl"
    for cell in network_study.scaling_cells([10, 1000], ["mlp"], ["future"]):
        network_study.append_result(dqn_row(**cell), results)
    network_study.append_result(dqn_row(num_bits=10, q_network="mlp", her_type="future",
                                        num_epochs=7), results)  # not a cell of the study
    rows = network_study.recorded_scaling_rows(results)
    assert sorted(row["num_bits"] for row in rows) == [10, 1000]
    assert all(row["num_epochs"] != 7 for row in rows)


def test_the_scaling_figure_has_a_line_per_network_and_her_type():
    rows = [dqn_row(num_bits=n, q_network=q, her_type=h)
            for n in (10, 100) for q in ("mlp", "bitwise_no_summary") for h in ("final", "future")]
    lines = {line.get_gid() for line in network_study.plot_scaling(rows).axes[0].get_lines()}
    assert lines == {"mlp_final", "mlp_future", "bitwise_no_summary_final",
                     "bitwise_no_summary_future"}


def test_the_scaling_figure_marks_the_held_1000_bit_runs_at_their_lowest_window():
    rows = [dqn_row(num_bits=n, q_network="bitwise_no_summary", her_type="future")
            for n in (10, 1000)]
    held = [dqn_row(**cell, success_by_epoch=[0.0] * 60 + [1.0] * 240)
            for cell in network_study.HELD_CELLS]
    held[1]["success_by_epoch"][-30] = 0.0  # one failed epoch of one seed: 49 of 50 windows
    [star] = [line for line in network_study.plot_scaling(rows, held).axes[0].get_lines()
              if line.get_gid() == "held"]
    assert list(star.get_xdata()) == [1000] and list(star.get_ydata()) == [0.98]


def test_held_is_the_lowest_50_epoch_mean_ending_in_the_last_100_epochs():
    def failing_at(epoch):  # 200 epochs; the last 100 windows cover epochs 51 to 199
        return [0.0 if index == epoch else 1.0 for index in range(200)]

    assert network_study.held_over_last_epochs(failing_at(50)) == pytest.approx(1.0)
    assert network_study.held_over_last_epochs(failing_at(51)) == pytest.approx(0.98)
    assert network_study.held_over_last_epochs(failing_at(199)) == pytest.approx(0.98)


@pytest.mark.parametrize(("args", "complaint"), [
    (["dqn", "--q_network", "cnn"], "unknown 'cnn'"),
    (["fit", "--num_bits", "1"], "--num_bits: must be >= 2"),
    (["zero_shot", "--train_bits", "x"], "--train_bits"),
])
def test_bad_input_exits_2_with_one_line(args, complaint):
    result = subprocess.run([sys.executable, "-m", "research.network_study", *args], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and complaint in lines[0], result.stderr


def write_run(run_dir, losses, seconds):
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(run_dir))
    for epoch, (loss, second) in enumerate(zip(losses, seconds, strict=True)):
        writer.add_scalar("train_metrics/td_loss", loss, epoch)
        writer.add_scalar("timing/epoch_seconds", second, epoch)
    writer.close()


def test_compare_finds_runs_identical_whatever_their_timings(tmp_path):
    write_run(tmp_path / "a", [0.5, 0.25], [1.0, 2.0])
    write_run(tmp_path / "b", [0.5, 0.25], [3.0, 4.0])
    assert network_study.compare_scalars(tmp_path / "a", tmp_path / "b") == []


def test_compare_names_a_scalar_that_differs_in_one_value(tmp_path):
    write_run(tmp_path / "a", [0.5, 0.25], [1.0, 2.0])
    write_run(tmp_path / "b", [0.5, 0.2500001], [1.0, 2.0])
    assert network_study.compare_scalars(tmp_path / "a", tmp_path / "b") == [
        "train_metrics/td_loss"]


@pytest.mark.student_code  # trains with trainer.train, so it runs the students' code
def test_a_bitwise_network_without_a_summary_learns_eight_bits_with_her(tmp_path):
    from bit_flip_env import BitFlipEnv
    from config import TrainConfig
    from trainer import train

    config = TrainConfig(num_bits=8, num_epochs=30, her_type="future",
                         q_network="bitwise_no_summary", hidden_dim=16, random_seed=0)
    result = train(BitFlipEnv(8), tmp_path / "run", config, steps_per_episode=8, progress=False)
    assert sum(s.success_rate for s in result.history[-10:]) / 10 >= 0.9


@pytest.mark.parametrize("pairs, flips_only_differing_bits", [
    ({"00": -3.0, "01": -1.0, "10": -2.0, "11": -2.5}, True),
    ({"00": -1.5, "01": -1.0, "10": -2.0, "11": -2.5}, False),  # a 0 bit matching its goal
    ({"00": -3.0, "01": -1.0, "10": -2.0, "11": -1.5}, False),  # a 1 bit matching its goal
])
def test_pair_values_give_the_optimal_policy_only_when_both_differing_pairs_score_highest(
        pairs, flips_only_differing_bits):
    assert network_study.ranks_every_differing_bit_first(pairs) is flips_only_differing_bits


@pytest.mark.student_code  # trains with trainer.train, so it runs the students' code
def test_the_pair_values_of_a_network_that_learned_rank_the_differing_pairs_first(tmp_path):
    from bit_flip_env import BitFlipEnv
    from config import TrainConfig
    from q_network import load_checkpoint
    from trainer import train

    config = TrainConfig(num_bits=8, num_epochs=30, her_type="future",
                         q_network="bitwise_no_summary", hidden_dim=16, random_seed=0)
    train(BitFlipEnv(8), tmp_path / "run", config, steps_per_episode=8, progress=False)
    pairs = network_study.pair_values(load_checkpoint(tmp_path / "run")[0])
    assert set(pairs) == {"00", "01", "10", "11"}
    assert network_study.ranks_every_differing_bit_first(pairs)


def test_the_table_shows_the_main_py_flags_a_run_added_to_its_budget():
    text = network_study.table([dqn_row(extra_flags=["--epsilon", "0.05"])])
    assert "| 100 epochs --epsilon 0.05 |" in text


@pytest.mark.student_code  # runs main.py, so it runs the students' code
def test_a_dqn_row_keeps_every_epochs_success_rate_and_the_pair_values():
    row = network_study.dqn_cell(4, "bitwise_no_summary", 8, "future", seed=0, num_epochs=3)
    assert len(row["success_by_epoch"]) == 3
    assert all(0.0 <= rate <= 1.0 for rate in row["success_by_epoch"])
    assert set(row["pair_values"]) == {"00", "01", "10", "11"}


@pytest.mark.student_code  # runs main.py, so it runs the students' code
def test_a_dqn_cell_trains_a_network_that_main_py_does_not_offer():
    row = network_study.dqn_cell(4, "bitwise_relative", 8, "final", seed=0, num_epochs=2)
    assert row["q_network"] == "bitwise_relative" and len(row["success_by_epoch"]) == 2
