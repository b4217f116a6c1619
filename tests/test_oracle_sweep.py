"""A campaign point's key and seed: a point's key names everything it runs with, so a resumed
campaign reruns a point exactly when one of them changed."""

from __future__ import annotations

import copy
import hashlib
import json

import pytest

from bws_mj.sweep.spec import campaign_from_dict, canonical_hash, derived_seed

BASE = {
    "campaign": {"name": "keys", "seed": 7, "draws": 2},
    "scenario": {"params": "rate_2khz", "duration": 0.2},
    "set": {"reference.constant_window_start_s": 0.1},
    "axis": [{"name": "compensation", "values": ["full", "none"]},
             {"name": "torso.amplitude_m", "uniform": {"low": 0.003, "high": 0.017}}],
}


def _points(change=None):
    data = copy.deepcopy(BASE)
    if change:
        change(data)
    return campaign_from_dict(data).points


@pytest.fixture(scope="module")
def base_points():
    return _points()


def test_keys_are_the_hash_of_the_points_run_description(base_points):
    from bws_mj.sweep.point import point_spec

    for p in base_points:
        spec = point_spec(p.to_dict())
        text = json.dumps(spec.to_dict(), sort_keys=True, separators=(",", ":"))
        assert p.key == hashlib.sha256(text.encode()).hexdigest()[:16] == spec.key()
        assert p.options["seed"] == p.seed == spec.seed
    assert len({p.key for p in base_points}) == len(base_points) == 4
    assert [p.key for p in _points()] == [p.key for p in base_points]  # reproducible


def test_canonical_hash_ignores_key_order_and_sees_every_value():
    assert canonical_hash({"a": 1, "b": [1, 2]}) == canonical_hash({"b": [1, 2], "a": 1})
    assert canonical_hash({"a": 1}) != canonical_hash({"a": 2})
    assert len(canonical_hash({"a": 1}, 8)) == 8


def test_every_key_and_seed_changes_with_the_campaign_seed(base_points):
    other = _points(lambda d: d["campaign"].update(seed=8))
    assert all(a.seed != b.seed for a, b in zip(base_points, other))
    assert all(a.key != b.key for a, b in zip(base_points, other))


def test_per_draw_seeds_are_shared_across_cells_and_per_point_ones_are_not(base_points):
    assert [p.seed for p in base_points[:2]] == [p.seed for p in base_points[2:]]
    assert base_points[0].seed != base_points[1].seed
    per_point = _points(lambda d: d["campaign"].update(seeds="per-point"))
    assert len({p.seed for p in per_point}) == 4


def test_a_given_seed_is_used_and_keyed():
    a = _points(lambda d: d["scenario"].update(seed=3))
    b = _points(lambda d: d["scenario"].update(seed=4))
    assert {p.seed for p in a} == {3} and {p.seed for p in b} == {4}
    assert all(x.key != y.key for x, y in zip(a, b))


@pytest.mark.parametrize("change", [
    lambda d: d["set"].update({"reference.constant_window_start_s": 0.15}),  # the override
    lambda d: d["set"].update({"reference.constant_force_n": 250.0}),  # one more override
    lambda d: d["scenario"].update(duration=0.3),  # a scenario option
    lambda d: d["scenario"].update(seed=1),
    lambda d: d["campaign"].update(supervisor="fall-arrest"),
])
def test_each_override_option_and_supervisor_changes_every_key(base_points, change):
    other = _points(change)
    assert all(a.key != b.key for a, b in zip(base_points, other))


def test_an_axis_value_changes_the_key_of_its_points_only(base_points):
    """The two cells differ by compensation only, and with seeds per draw by nothing else."""
    full, none = base_points[:2], base_points[2:]
    for a, b in zip(full, none):
        assert a.values["compensation"] == "full" and b.values["compensation"] == "none"
        assert a.key != b.key and a.seed == b.seed
        assert a.options["compensation"] != b.options["compensation"]
    assert base_points[0].overrides == {"reference": {"constant_window_start_s": 0.1},
                                        "torso": {"amplitude_m": base_points[0].values[
                                            "torso.amplitude_m"]}}


def test_a_derived_axis_sets_its_parameters():
    points = _points(lambda d: d.update(axis=[{"name": "gait_speed_m_per_s",
                                                "values": [0.4, 0.8]}]) or
                     d["campaign"].update(draws=1))
    amp = [p.overrides["torso"]["amplitude_m"] for p in points]
    assert amp[0] != amp[1] and points[0].key != points[1].key


def test_derived_seed_range_and_dependence():
    seeds = {derived_seed(s, d) for s in range(5) for d in range(5)}
    assert len(seeds) == 25 and all(0 <= s < 2**31 for s in seeds)
    assert max(seeds) >= 2**30  # the whole range: all 25 below half of it has p = 3e-8
    assert derived_seed(1) == derived_seed(1) != derived_seed(2)
    assert derived_seed(1, {"a": 1}) != derived_seed(1, {"a": 2})
