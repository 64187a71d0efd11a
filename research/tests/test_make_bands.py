"""make_bands.py: the margin rule, merging a partial rerun, runs not checked, and the Markdown."""

import json

import pytest
from torch.utils.tensorboard import SummaryWriter

import check_results
import run_records
from course.docs.generated_docs import markers, read_block
from research import make_bands
from run_metrics import REWARD_TAG, SUCCESS_TAG, WINDOW


@pytest.mark.parametrize("path", make_bands.DOCS, ids=lambda path: path.name)
def test_expected_results_tables_are_generated_from_the_bands_file(path):
    block = read_block(path.read_text(), make_bands.BLOCK)
    assert block == make_bands.markdown(check_results.load_bands()), (
        f"{path.name} disagrees with expected_results.json: python -m research.make_bands "
        "--write_docs")


def test_shipped_bands_file_is_up_to_date_with_its_own_numbers():
    bands = check_results.load_bands()
    assert make_bands.with_conclusions(make_bands.upgraded(bands)) == bands, (
        "python -m research.make_bands --from_file")


def test_band_widens_the_seed_range_by_its_width_on_each_side():
    assert make_bands.band([-110.0, -104.0], floor=1.0) == {"low": -116.0, "high": -98.0}


def test_band_of_seeds_that_agree_is_widened_by_the_floor_and_clipped():
    assert make_bands.band([1.0, 1.0, 1.0], floor=0.02, low_limit=0.0, high_limit=1.0) == {
        "low": 0.98, "high": 1.0}


def test_first_epoch_band_accepts_never_when_a_seed_never_reached_it():
    band = make_bands.first_epoch_band([100, 120, None], num_epochs=500)
    assert band == {"low": 80, "high": 140, "never": True}
    assert make_bands.first_epoch_band([None, None], num_epochs=500) == {
        "low": None, "high": None, "never": True}


def test_first_epoch_band_starts_no_earlier_than_the_first_full_window():
    assert make_bands.first_epoch_band([49, 50], num_epochs=500)["low"] == WINDOW - 1


def test_first_epoch_band_ends_no_later_than_the_runs_last_epoch():
    assert make_bands.first_epoch_band([545, 953], num_epochs=1000)["high"] == 999


def test_order_needs_half_the_smallest_gap_and_allows_twice_the_largest_spread():
    def entry(her_type, values):
        return {"env": "bit_flip", "num_bits": 15, "her_type": her_type,
                "measured": {seed: {"success": s, "first_090": f}
                             for seed, (s, f) in values.items()}}
    entries = [entry("no_hindsight", {"42": (0.0, None), "43": (0.2, None)}),
               entry("final", {"42": (1.0, 100), "43": (1.0, 110)}),
               entry("random", {"42": (1.0, 104), "43": (0.9, 100)}),
               entry("future", {"42": (1.0, 98), "43": (1.0, 130)})]
    order = make_bands.order_entry(entries)
    assert order["smallest_gap_measured"] == pytest.approx(0.7)
    assert order["min_success_gap"] == pytest.approx(0.35)
    assert (order["largest_spread_measured"], order["max_first_epoch_spread"]) == (30, 60)


def test_not_checked_reason_states_the_spread_of_the_seeds():
    entry = {"name": "sawyer_reach_no_hindsight",
             "measured": {"42": {"success": 0.5125, "first_090": None},
                          "43": {"success": 0.9962, "first_090": 686}}}
    reason = make_bands.not_checked_reason(entry)
    assert "over 2 seeds of correct solutions" in reason
    assert "ranged from 0.512 to 0.996 and 1 never reached a 50-epoch mean of 0.9" in reason


def test_run_not_in_not_checked_has_no_reason():
    assert make_bands.not_checked_reason({"name": "sawyer_reach_final", "measured": {}}) is None


def test_markdown_says_which_run_is_not_checked_and_why():
    bands = check_results.load_bands()
    bands["runs"][0]["not_checked"] = "the seeds spread from 0.1 to 0.9"
    text = make_bands.markdown(bands)
    assert "| 6 bits, 250 epochs, no HER | 1, 3a | not checked (see below) | — | — |" in text
    assert "6 bits, 250 epochs, no HER: not checked. The seeds spread from 0.1 to 0.9." in text


def test_older_file_layout_becomes_measurement_1_named_by_every_entry():
    old = {"seeds": [42], "measured": {"workers": 2}, "runs": [{"name": "a", "seeds": [42]},
                                                               {"name": "b", "seeds": [42, 43]}]}
    new = make_bands.upgraded(old)
    assert new["measurements"] == [{"id": 1, "runs": ["a", "b"], "run_count": 3, "workers": 2}]
    assert [e["measurement"] for e in new["runs"]] == [1, 1]
    assert "measured" not in new


def test_merge_drops_a_measurement_that_no_entry_comes_from_any_more():
    old = make_bands.upgraded(check_results.load_bands())
    replaced = [dict(e, measurement=2) for e in old["runs"]]
    bands = make_bands.merged(old, replaced, {"id": 2})
    assert [m["id"] for m in bands["measurements"]] == [2]


def write_run(log_root, run, num_epochs=60):
    """A finished run folder as main.py writes it, made with the current student code."""
    run_dir = log_root / run.name
    run_dir.mkdir(parents=True)
    provenance = run_records.new_provenance(run.num_epochs) | {
        "status": "complete", "epochs_completed": run.num_epochs,
        "started": "2026-03-01T10:00:00+00:00", "ended": "2026-03-01T10:01:40+00:00"}
    config = {"env": run.env, "num_bits": run.num_bits, "num_epochs": run.num_epochs,
              "her_type": run.her_type, "random_seed": run.seed, "provenance": provenance}
    (run_dir / "config.json").write_text(json.dumps(config))
    learns = run.her_type != "no_hindsight"
    writer = SummaryWriter(log_dir=str(run_dir))
    for epoch in range(num_epochs):
        writer.add_scalar(SUCCESS_TAG, 1.0 if learns else 0.0, epoch)
        writer.add_scalar(REWARD_TAG, -184.0 - (run.seed - 42) if learns else -400.0, epoch)
    writer.close()


@pytest.fixture
def partial_rerun(tmp_path, monkeypatch):
    """``--only`` on a copy of the shipped bands, with a fake runner and docs of its own."""
    out = tmp_path / "expected_results.json"
    out.write_text(json.dumps(check_results.load_bands()))
    docs = tmp_path / "README.md"
    begin, end = markers(make_bands.BLOCK)
    docs.write_text(f"intro\n{begin}\nold\n{end}\n")
    monkeypatch.setattr(make_bands, "DOCS", (docs,))
    monkeypatch.setattr(make_bands, "SEEDS", (42, 43))
    started = []

    def fake_runs(runs, log_root, workers):
        started.extend(run.name for run in runs)
        for run in runs:
            write_run(log_root, run)

    monkeypatch.setattr(make_bands, "run_missing", fake_runs)

    def rerun(*names):
        args = ["--only", *names, "--out", str(out), "--log_root", str(tmp_path / "logs")]
        assert make_bands.main(args) == 0
        return json.loads(out.read_text()), started
    return rerun


def test_only_runs_just_the_named_problems_runs(partial_rerun):
    _, started = partial_rerun("3c")
    assert started == ["bit_flip_25bits_no_hindsight_seed42", "bit_flip_25bits_no_hindsight_seed43",
                       "bit_flip_25bits_final_seed42", "bit_flip_25bits_final_seed43"]


def test_only_replaces_the_named_entries_and_keeps_the_others(partial_rerun):
    before = make_bands.upgraded(check_results.load_bands())
    bands, _ = partial_rerun("bit_flip_25bits_final")
    after = {e["name"]: e for e in bands["runs"]}
    assert after["bit_flip_25bits_final"]["seeds"] == [42, 43]
    assert after["bit_flip_25bits_final"]["measured"]["43"] == {
        "success": 1.0, "reward": -185.0, "first_090": 49}
    kept = [e for e in before["runs"] if e["name"] != "bit_flip_25bits_final"]
    assert [after[e["name"]] for e in kept] == kept


def test_only_records_its_own_measurement_and_keeps_the_earlier_one(partial_rerun):
    bands, _ = partial_rerun("bit_flip_25bits_final")
    first, second = bands["measurements"]
    assert first == make_bands.upgraded(check_results.load_bands())["measurements"][0]
    assert (second["id"], second["runs"], second["run_count"]) == (
        2, ["bit_flip_25bits_final"], 2)
    assert (second["runs_started"], second["run_seconds_total"]) == (
        "2026-03-01T10:00:00+00:00", 200)
    assert second["student_code"] == run_records.student_code_hashes()
    entry = next(e for e in bands["runs"] if e["name"] == "bit_flip_25bits_final")
    assert entry["measurement"] == 2


def test_only_with_an_unknown_name_exits_2_with_one_line(partial_rerun, capsys):
    with pytest.raises(SystemExit) as exit_info:
        partial_rerun("3e")
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--only 3e: not a problem" in lines[0], lines
