"""make_bands.py: the margin rule, and the Markdown tables that come from the bands file."""

import pytest

import check_results
from research import make_bands


@pytest.mark.parametrize("path", make_bands.DOCS, ids=lambda path: path.name)
def test_expected_results_tables_are_generated_from_the_bands_file(path):
    block = make_bands.generated_block(path.read_text())
    assert block == make_bands.markdown(check_results.load_bands()), (
        f"{path.name} disagrees with expected_results.json: python -m research.make_bands "
        "--write_docs")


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
    assert make_bands.first_epoch_band([49, 50], num_epochs=500)["low"] == check_results.WINDOW - 1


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


def test_markdown_without_its_markers_is_an_error(tmp_path):
    path = tmp_path / "README.md"
    with pytest.raises(SystemExit, match="exactly one pair"):
        make_bands.replace_block("# no markers here\n", "table", path)


def test_block_between_the_markers_is_replaced_and_the_rest_kept():
    text = f"before\n{make_bands.BEGIN}\nold table\n{make_bands.END}\nafter\n"
    assert make_bands.replace_block(text, "new table", None) == (
        f"before\n{make_bands.BEGIN}\nnew table\n{make_bands.END}\nafter\n")
