"""``check_results.py`` on hand-made run folders, against hand-made bands."""

import copy
import json

import pytest
from torch.utils.tensorboard import SummaryWriter

import check_results
import experiments
import run_records
from run_metrics import REWARD_TAG, SUCCESS_TAG

EPOCHS = 120  # the test's "handout" runs are short; their bands are made up below
SEED = 42


def entry(env, num_bits, her_type, success, first, reward):
    return {"name": f"{env}_{num_bits}_{her_type}", "env": env, "num_bits": num_bits,
            "num_epochs": EPOCHS, "her_type": her_type, "problems": [],
            "bands": {"success": {"low": success[0], "high": success[1]},
                      "reward": {"low": reward[0], "high": reward[1]},
                      "first_090": first}}


REACHES = {"low": 49, "high": 55, "never": False}
NEVER = {"low": None, "high": None, "never": True}
BANDS = {
    "seeds": [42, 43, 44, 45, 46],
    "runs": [
        entry("bit_flip", 15, "no_hindsight", (0.0, 0.02), NEVER, (-240.0, -230.0)),
        *[entry("bit_flip", 15, her, (0.95, 1.0), REACHES, (-110.0, -100.0))
          for her in ("final", "random", "future")],
        entry("sawyer_reach", None, "final", (0.95, 1.0), REACHES, (-25.0, -18.0)),
    ],
    "order_15bits": {"min_success_gap": 0.45, "max_first_epoch_spread": 10},
}


@pytest.fixture
def bands_file(tmp_path):
    def write(bands=BANDS):
        path = tmp_path / "bands.json"
        path.write_text(json.dumps(bands))
        return str(path)
    return write


def write_run(root, her_type, success, reward, *, env="bit_flip", seed=SEED, flags=None,
              **provenance):
    """A run folder as main.py writes it: config.json (completed with the current code unless
    ``provenance`` says otherwise) and an event file with one point per epoch."""
    bits = "_15bits" if env == "bit_flip" else ""
    run_dir = root / f"{env}{bits}_{her_type}_seed{seed}"
    run_dir.mkdir(parents=True)
    config = {"env": env, "num_bits": 15 if env == "bit_flip" else 6, "num_epochs": EPOCHS,
              "her_type": her_type, "random_seed": seed} | (flags or {})
    config["provenance"] = run_records.new_provenance(EPOCHS) | {
        "status": "complete", "epochs_completed": EPOCHS} | provenance
    (run_dir / "config.json").write_text(json.dumps(config))
    writer = SummaryWriter(log_dir=str(run_dir))
    for epoch in range(EPOCHS):
        writer.add_scalar(SUCCESS_TAG, success[epoch], epoch)
        writer.add_scalar(REWARD_TAG, reward[epoch], epoch)
    writer.close()
    return run_dir


def constant(value):
    return [value] * EPOCHS


def learns_at(epoch):
    """Success 0 before ``epoch``, 1 from it on."""
    return [0.0] * epoch + [1.0] * (EPOCHS - epoch)


def run_check(capsys, bands_path, *folders):
    code = check_results.main([*map(str, folders), "--bands", bands_path])
    return code, capsys.readouterr().out


def test_run_inside_its_bands_passes(tmp_path, bands_file, capsys):
    write_run(tmp_path, "final", constant(1.0), constant(-104.0))
    code, out = run_check(capsys, bands_file(), tmp_path)
    assert code == 0, out
    assert "| 15 bits, final | 42 | 1.000 (0.950 to 1.000) | 49 (49–55) | -104.0 (-110.0 to " \
           "-100.0) | in band |" in out
    assert out.rstrip().endswith("1 of 1 handout runs within their bands: PASS")


def test_her_run_that_never_succeeds_is_flagged_with_the_relabeling_hint(tmp_path, bands_file,
                                                                          capsys):
    write_run(tmp_path, "final", constant(0.0), constant(-240.0))
    code, out = run_check(capsys, bands_file(), tmp_path)
    assert code == 1
    assert "OUT OF BAND 15 bits, final, seed 42" in out
    assert "0.000 is 0.950 below the band" in out
    assert "update_replay_buffer's 'final' branch: whether its relabeled copies are added" in out


def test_low_success_with_an_in_band_reward_points_at_how_succeeded_is_set(tmp_path, bands_file,
                                                                          capsys):
    write_run(tmp_path, "final", constant(0.5), constant(-20.0), env="sawyer_reach")
    code, out = run_check(capsys, bands_file(), tmp_path)
    assert code == 1
    assert "OUT OF BAND Sawyer reach, final" in out
    assert "run_episode.py: how `succeeded` is set" in out


def test_late_learner_points_at_which_transitions_its_goals_are_drawn_from(tmp_path, bands_file,
                                                                           capsys):
    write_run(tmp_path, "future", learns_at(40), constant(-104.0))
    code, out = run_check(capsys, bands_file(), tmp_path)
    assert code == 1
    assert "epoch 84 is 29 epochs later than the band" in out
    assert "'future' branch: which transitions its new goals are drawn from" in out


def test_her_no_better_than_no_her_breaks_the_15_bit_order(tmp_path, bands_file, capsys):
    wide = copy.deepcopy(BANDS)  # future's band lets it through, so the order alone flags it
    wide["runs"][3]["bands"] = {"success": {"low": 0.0, "high": 1.0},
                                "reward": {"low": -240.0, "high": 0.0}, "first_090": NEVER}
    write_run(tmp_path, "no_hindsight", constant(0.0), constant(-240.0))
    for her_type in ("final", "random"):
        write_run(tmp_path, her_type, constant(1.0), constant(-104.0))
    write_run(tmp_path, "future", constant(0.0), constant(-240.0))
    code, out = run_check(capsys, bands_file(wide), tmp_path)
    assert code == 1
    assert "4 of 4 handout runs within their bands" in out
    assert "ORDER 15 bits, seed 42: future is no better than no HER" in out
    assert "'future' branch: whether its relabeled copies are added" in out


def test_her_types_far_apart_break_the_15_bit_order(tmp_path, bands_file, capsys):
    wide = copy.deepcopy(BANDS)
    wide["runs"][2]["bands"]["first_090"] = {"low": 49, "high": 100, "never": False}  # random
    write_run(tmp_path, "no_hindsight", constant(0.0), constant(-240.0))
    write_run(tmp_path, "final", constant(1.0), constant(-104.0))
    write_run(tmp_path, "random", learns_at(40), constant(-104.0))
    write_run(tmp_path, "future", constant(1.0), constant(-104.0))
    code, out = run_check(capsys, bands_file(wide), tmp_path)
    assert code == 1
    assert "ORDER 15 bits, seed 42: random reaches 0.9 35 epochs after final" in out


def test_stale_handout_run_without_a_current_one_is_not_checked_and_fails(tmp_path, bands_file,
                                                                          capsys):
    write_run(tmp_path, "final", constant(1.0), constant(-104.0),
              student_code={"trainer.py": "0" * 16, "run_episode.py": "0" * 16})
    code, out = run_check(capsys, bands_file(), tmp_path)
    assert code == 1
    assert "NOT CHECKED" in out and "made with another trainer.py and run_episode.py" in out
    assert out.rstrip().endswith("1 run not checked: FAIL")  # the verdict says why


def test_run_with_other_flags_than_the_handout_is_not_checked(tmp_path, bands_file, capsys):
    write_run(tmp_path, "final", constant(1.0), constant(-104.0))
    write_run(tmp_path, "random", constant(0.0), constant(-240.0), flags={"lr": 0.1})
    code, out = run_check(capsys, bands_file(), tmp_path)
    assert code == 0, out
    assert "1 runs with other flags than the handout's have no band" in out


def test_run_whose_band_is_marked_not_checked_shows_its_numbers_and_the_reason(
        tmp_path, bands_file, capsys):
    bands = copy.deepcopy(BANDS)
    bands["runs"][4]["not_checked"] = "correct seeds range from 0.5 to 1.0"  # Sawyer, final
    write_run(tmp_path, "final", constant(1.0), constant(-104.0))
    write_run(tmp_path, "final", constant(0.0), constant(-50.0), env="sawyer_reach")
    code, out = run_check(capsys, bands_file(bands), tmp_path)
    assert code == 0, out  # the Sawyer run is out of its band, but that band is not checked
    assert "| Sawyer reach, final | 42 | 0.000 | never | -50.0 | not checked |" in out
    assert "not checked, Sawyer reach, final: correct seeds range from 0.5 to 1.0" in out
    assert out.rstrip().endswith("1 of 1 handout runs within their bands: PASS")


def test_missing_folder_names_the_folder_experiments_writes_into(tmp_path, bands_file,
                                                                  monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / experiments.DEFAULT_LOG_ROOT / "bit_flip_15bits_final_seed42").mkdir(parents=True)
    with pytest.raises(SystemExit):
        check_results.main(["logs/bit_flip_15bits_final_seed42", "--bands", bands_file()])
    assert ("did you mean logs/experiments/bit_flip_15bits_final_seed42?"
            in capsys.readouterr().err)


def test_no_handout_run_found_says_where_experiments_writes_them(tmp_path, bands_file, capsys):
    with pytest.raises(SystemExit):
        check_results.main([str(tmp_path), "--bands", bands_file()])
    assert f"which writes them into {experiments.DEFAULT_LOG_ROOT}/" in capsys.readouterr().err


def test_handout_run_without_a_band_yet_is_named_so_not_as_a_run_with_other_flags(
        tmp_path, bands_file, capsys):
    write_run(tmp_path, "final", constant(1.0), constant(-104.0))
    # The 6-bit final run of problem 3a, which these bands have no entry for.
    write_run(tmp_path / "six", "final", constant(1.0), constant(-33.0),
              flags={"num_bits": 6, "num_epochs": 250})
    code, out = run_check(capsys, bands_file(), tmp_path)
    assert code == 0, out
    assert "no band yet for" in out and "six" in out
    assert "other flags" not in out


def test_only_runs_without_a_band_yet_do_not_pass(tmp_path, bands_file, capsys):
    write_run(tmp_path, "final", constant(1.0), constant(-33.0),
              flags={"num_bits": 6, "num_epochs": 250})
    code, out = run_check(capsys, bands_file(), tmp_path)
    assert code == 1, out
    assert "no band yet for" in out
    assert out.rstrip().endswith("no handout run had a band to check it against: NOT CHECKED")


@pytest.mark.parametrize("make", ["missing", "no_runs", "bad_bands"])
def test_bad_input_exits_2_with_one_line_on_stderr(tmp_path, bands_file, capsys, make):
    folder = tmp_path / "logs"
    bands = bands_file()
    if make != "missing":
        folder.mkdir()
    if make == "bad_bands":
        write_run(folder, "final", constant(1.0), constant(-104.0))
        (tmp_path / "bands.json").write_text("{not json")
    with pytest.raises(SystemExit) as exit_info:
        check_results.main([str(folder), "--bands", bands])
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("check_results.py: error:"), lines


def test_each_seed_of_the_shipped_bands_lies_inside_its_own_band():
    bands = check_results.load_bands()
    for e in bands["runs"]:
        assert sorted(e["measured"]) == [str(seed) for seed in e["seeds"]]
        for seed, values in e["measured"].items():
            problems = {m: check_results.outside(m, values[m], e["bands"][m])
                        for m in check_results.METRICS}
            assert problems == dict.fromkeys(check_results.METRICS), (e["name"], seed)


def test_shipped_bands_cover_every_handout_run_over_at_least_5_seeds():
    bands = check_results.load_bands()
    handout = [(run.env, run.num_bits, run.num_epochs, run.her_type)
               for run in experiments.select_runs(["all"])]
    assert [(e["env"], e["num_bits"], e["num_epochs"], e["her_type"])
            for e in bands["runs"]] == handout
    assert all(len(e["seeds"]) >= check_results.MIN_SEEDS for e in bands["runs"])
