"""scaling_study.py: which runs it makes, and the success-against-bits figure."""

import numpy as np

from experiments import RunResult, RunSpec
from research import scaling_study
from run_metrics import run_metrics


def metrics(success_rates):
    return run_metrics(success_rates, [-1.0] * len(success_rates))


def test_dry_run_lists_every_bit_count_and_her_type(capsys):
    assert scaling_study.main(["--bits", "10", "30", "--dry_run", "--log_root", "out"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 * 3
    assert lines[0] == ("python main.py --env bit_flip --num_bits 10 --num_epochs 300 "
                        "--her_type no_hindsight --random_seed 42 --log_dir out "
                        "--run_name bit_flip_10bits_no_hindsight_seed42")
    assert "--num_bits 30 --num_epochs 900 --her_type future" in lines[-1]


def test_epochs_grow_with_the_number_of_bits_from_250():
    assert [scaling_study.epochs_for(n) for n in (5, 8, 9, 50)] == [250, 250, 270, 1500]


def test_final_success_averages_the_last_50_epochs_per_seed():
    results = [
        RunResult(RunSpec("bit_flip", 10, 300, "final", 42), "done", 1.0,
                  metrics=metrics([0.0] * 100 + [1.0] * 50)),
        RunResult(RunSpec("bit_flip", 10, 300, "final", 43), "done", 1.0,
                  metrics=metrics([0.5] * 150)),
    ]
    assert scaling_study.final_success(results) == {"final": {10: [1.0, 0.5]}}


def test_figure_has_one_line_per_her_type_through_the_seed_means():
    success = {"no_hindsight": {5: [1.0, 0.8], 10: [0.0, 0.0]},
               "future": {5: [1.0, 1.0], 10: [1.0, 0.6]}}
    figure = scaling_study.plot_scaling(success)
    lines = {line.get_gid(): line for line in figure.axes[0].get_lines()}
    assert set(lines) == {"no_hindsight", "future"}
    np.testing.assert_allclose(lines["no_hindsight"].get_ydata(), [0.9, 0.0])
    np.testing.assert_allclose(lines["future"].get_xdata(), [5, 10])
    np.testing.assert_allclose(lines["future"].get_ydata(), [1.0, 0.8])
