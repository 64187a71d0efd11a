"""Course tooling: every graded probe's inputs depend on its own id alone, so adding, removing or
reordering graded tests leaves every other test's inputs as they were."""

import json

import pytest

from course.grade.graded_tests import base, build_suite, episodes, relabel


def inputs_by_probe():
    groups, _ = build_suite()
    return {probe.id: json.dumps(probe.request(), sort_keys=True)
            for group in groups for probe in group.probes}


def assert_same_inputs_where_shared(before, after):
    shared = set(before) & set(after)
    assert shared
    changed = sorted(probe_id for probe_id in shared if before[probe_id] != after[probe_id])
    assert not changed, f"inputs changed: {changed}"


def test_the_suite_gives_the_same_inputs_each_time_it_is_built():
    assert inputs_by_probe() == inputs_by_probe()


@pytest.mark.parametrize("module", [relabel, episodes], ids=["relabel", "run_episode"])
def test_adding_a_random_episode_changes_no_other_probes_inputs(monkeypatch, module):
    before = inputs_by_probe()
    monkeypatch.setattr(module, "NUM_RANDOM_EPISODES", module.NUM_RANDOM_EPISODES + 3)
    after = inputs_by_probe()
    assert len(after) > len(before)
    assert_same_inputs_where_shared(before, after)


def test_removing_a_strategy_and_reordering_the_others_changes_no_other_probes_inputs(
        monkeypatch):
    before = inputs_by_probe()
    monkeypatch.setattr(relabel, "STRATEGIES", ("random", "final"))
    monkeypatch.setattr(relabel, "PUBLIC_TWINS", {name: twins for name, twins in
                                                  relabel.PUBLIC_TWINS.items()
                                                  if not name.startswith("future.")})
    after = inputs_by_probe()
    assert not any(probe_id.startswith("future/") for probe_id in after)
    assert_same_inputs_where_shared(before, after)


def test_no_two_probes_draw_the_same_inputs():
    inputs = {probe_id: json.loads(text)["args"] for probe_id, text in inputs_by_probe().items()}
    drawn = [json.dumps(args.get("states") or args.get("script") or args.get("weights"))
             for args in inputs.values() if args.get("states") or args.get("script")]
    assert len(drawn) > 50 and len(set(drawn)) == len(drawn)


def test_a_new_inputs_version_gives_every_drawn_probe_new_inputs(monkeypatch):
    before = inputs_by_probe()
    monkeypatch.setattr(base, "INPUTS_VERSION", base.INPUTS_VERSION + "-next")
    after = inputs_by_probe()
    assert set(after) == set(before)
    drawn = [probe_id for probe_id, text in before.items()
             if json.loads(text)["kind"] != "train"]  # the training probe draws nothing
    assert drawn and all(before[probe_id] != after[probe_id] for probe_id in drawn)
