"""Every kind of parameter check, on every field it applies to: a value just past its bound
is refused naming the field and the bound, a value at or within it is not refused for it."""

from __future__ import annotations

import dataclasses
import math

import pytest

from bws_mj.errors import ParameterError
from bws_mj.params import ParamSet
from bws_mj.params.fields import FINITE, NONNEGATIVE, POSITIVE

P = ParamSet()
SECTIONS = [f.name for f in dataclasses.fields(ParamSet) if dataclasses.is_dataclass(
    getattr(P, f.name))]


def _fields(kind):
    out = []
    for s in SECTIONS:
        for f in dataclasses.fields(getattr(P, s)):
            t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
            plain = t in ("float", "int") and not f.metadata.get("per_parameter")
            floats = bool(f.metadata.get("floats"))
            names = t.startswith("tuple") and not f.metadata.get("per_parameter") and not floats
            if ((kind == "number" and plain) or (kind == t == "bool") or (kind == t == "str")
                    or (kind == "names" and names) or (kind == "floats" and floats)
                    or (kind == "per_parameter" and f.metadata.get("per_parameter"))):
                out.append((s, f))
    assert out, kind
    return out


def _refused(section, name, value):
    """Returns the message refusing the section with ``name`` = value, or None. The section
    is built directly, so that fields a parameter file may not set are checked too."""
    sec = getattr(P, section)
    try:
        type(sec)(**{**dataclasses.asdict(sec), name: value})
    except ParameterError as exc:
        return str(exc)
    return None


def test_every_kind_of_field_is_present():
    kinds = {f.metadata.get("check", POSITIVE) for _, f in _fields("number")}
    assert kinds == {POSITIVE, NONNEGATIVE, FINITE}


def test_a_number_field_refuses_text_booleans_and_non_finite_values():
    for s, f in _fields("number"):
        for bad, needle in (("1.0", "must be a number"), (True, "must be a number"),
                            (math.nan, "finite"), (math.inf, "finite"), (-math.inf, "finite")):
            msg = _refused(s, f.name, bad)
            assert msg is not None and f"{s}.{f.name}" in msg and needle in msg, (s, f.name, bad)


def test_positive_fields_refuse_zero_and_accept_a_small_positive_value():
    for s, f in _fields("number"):
        if f.metadata.get("check", POSITIVE) != POSITIVE:
            continue
        for bad in (0.0, -1e-9):
            msg = _refused(s, f.name, bad)
            assert msg is not None and f"{s}.{f.name} must be > 0" in msg, (s, f.name, bad)
        msg = _refused(s, f.name, 1e-6) or ""
        assert f"{s}.{f.name} must be > 0" not in msg, msg
        assert f.metadata["unit"] in (_refused(s, f.name, 0.0) or "")


def test_nonnegative_fields_refuse_a_negative_value_and_accept_zero():
    for s, f in _fields("number"):
        if f.metadata.get("check") != NONNEGATIVE:
            continue
        msg = _refused(s, f.name, -1e-9)
        assert msg is not None and f"{s}.{f.name} must be >= 0" in msg, (s, f.name)
        msg = _refused(s, f.name, 0.0) or ""
        assert f"{s}.{f.name} must be" not in msg or "must be >= 0" not in msg, msg


def test_finite_fields_take_any_sign():
    for s, f in _fields("number"):
        if f.metadata.get("check") != FINITE:
            continue
        for v in (-1.0, 0.0):
            msg = _refused(s, f.name, v) or ""
            assert "must be >" not in msg or f"{s}.{f.name}" not in msg, msg


def test_boolean_fields_take_true_or_false_only():
    for s, f in _fields("bool"):
        for bad in (1, 0.0, "true"):
            msg = _refused(s, f.name, bad)
            assert msg is not None and f"{s}.{f.name} must be true or false" in msg
        assert "true or false" not in (_refused(s, f.name, not getattr(P, s).__dict__[f.name])
                                       or "")


def test_choice_fields_take_one_of_their_names():
    for s, f in _fields("str"):
        choices = f.metadata.get("choices", ())
        msg = _refused(s, f.name, "no-such-name")
        if choices:
            assert msg is not None and f"{s}.{f.name} must be one of" in msg
            for c in choices:
                assert f"{s}.{f.name} must be one of" not in (_refused(s, f.name, c) or "")
        assert f"{s}.{f.name} must be one of" in (_refused(s, f.name, 3) or "")


def test_name_lists_refuse_other_values_and_repeats():
    for s, f in _fields("names"):
        for bad, needle in ((3, "list of names"), ([""], "list of names"), ([1], "list of names")):
            msg = _refused(s, f.name, bad)
            assert msg is not None and f"{s}.{f.name}" in msg and needle in msg
        good = list(getattr(P, s).__dict__[f.name])
        if good:
            msg = _refused(s, f.name, good + good[:1])
            assert msg is not None and "twice" in msg


def test_number_lists_take_their_length_of_finite_numbers_passing_the_check():
    for s, f in _fields("floats"):
        n = f.metadata["floats"]
        good = list(getattr(P, s).__dict__[f.name])
        assert len(good) == n and _refused(s, f.name, good) is None
        for bad in (good[:-1], good + [1.0], 1.0, "x", good[:-1] + [True], good[:-1] + [math.nan]):
            msg = _refused(s, f.name, bad)
            assert msg is not None and f"{s}.{f.name}" in msg, (s, f.name, bad)
            assert f"{n} numbers" in msg or f"{n} finite numbers" in msg, msg
        if f.metadata.get("check", POSITIVE) == POSITIVE:
            msg = _refused(s, f.name, good[:-1] + [0.0])
            assert msg is not None and "> 0" in msg, (s, f.name)


def test_per_parameter_fields_take_one_number_or_eight_positive_ones():
    for s, f in _fields("per_parameter"):
        for bad in ([1.0] * 7, [1.0] * 9, "x", True, [1.0] * 7 + [True]):
            msg = _refused(s, f.name, bad)
            assert msg is not None and "list of 8 numbers" in msg, (s, f.name, bad)
        for bad in ([1.0] * 7 + [0.0], [1.0] * 7 + [math.nan], -1.0):
            msg = _refused(s, f.name, bad)
            assert msg is not None and "finite numbers > 0" in msg, (s, f.name, bad)


@pytest.mark.parametrize(("overrides", "needle"), [
    ({"adaptation": {"law": "dead-zone", "dead_zone_n": 300.0}}, "must be smaller than"),
    ({"multibody": {"fall_leg_force_fraction": 1.0 + 1e-9}}, "must be in [0, 1]"),
    ({"rope": {"mass_segments": 1}}, "whole number in [2, 16]"),
    ({"rope": {"mass_segments": 17}}, "whole number in [2, 16]"),
    ({"rope": {"mass_segments": 2.5}}, "whole number in [2, 16]"),
    ({"rope": {"fill_factor": 1.0 + 1e-9}}, "must be in (0, 1]"),
    ({"rope": {"capstan_mu": 2.0 + 1e-9}}, "must be in [0, 2]"),
    ({"adaptation": {"initial_estimate_ratio": 0.5, "box_low_ratio": 0.6}}, "must hold"),
    ({"adaptation": {"initial_estimate_ratio": 0.5, "box_high_ratio": 0.4}}, "must hold"),
    ({"adaptation": {"law": "sigma", "sigma_per_s": 0.0}}, "sigma_per_s must be > 0"),
    ({"adaptation": {"law": "e-mod", "e_mod_s_per_n": 0.0}}, "e_mod_s_per_n must be > 0"),
    ({"adaptation": {"law": "dead-zone", "dead_zone_n": 0.0}}, "dead_zone_n must be > 0"),
    ({"torso": {"amplitude_m": 0.05 + 1e-9}}, "is over torso.max_amplitude_m"),
])
def test_cross_field_checks_refuse_just_past_their_bound(overrides, needle):
    with pytest.raises(ParameterError) as exc:
        ParamSet().replace(overrides)
    assert needle in str(exc.value)


@pytest.mark.parametrize("overrides", [
    {"adaptation": {"law": "dead-zone", "dead_zone_n": 299.0}},
    {"multibody": {"fall_leg_force_fraction": 1.0}},
    {"rope": {"mass_segments": 2}}, {"rope": {"mass_segments": 16}},
    {"rope": {"fill_factor": 1.0}}, {"rope": {"capstan_mu": 2.0}},
    {"adaptation": {"initial_estimate_ratio": 0.5, "box_low_ratio": 0.5, "box_high_ratio": 0.5}},
    {"adaptation": {"law": "sigma", "sigma_per_s": 1e-3}},
    {"adaptation": {"law": "e-mod", "e_mod_s_per_n": 1e-3}},
    {"torso": {"amplitude_m": 0.05}},
])
def test_cross_field_checks_accept_their_bound(overrides):
    ParamSet().replace(overrides)


def test_sigmoid_times_must_be_in_order():
    r = P.reference
    with pytest.raises(ParameterError, match="must be later than"):
        ParamSet().replace({"reference": {"sigmoid_t2_s": r.sigmoid_t1_s}})
    ParamSet().replace({"reference": {"sigmoid_t2_s": r.sigmoid_t1_s + 1e-6}})


def test_fibre_law_stiffness_must_stay_positive_over_the_operating_tensions():
    with pytest.raises(ParameterError, match="fibre-law stiffness"):
        ParamSet().replace({"rope": {"fibre_alpha": 10.0, "fibre_beta_per_pct": -0.1}})
    ParamSet().replace({"rope": {"fibre_alpha": 10.0, "fibre_beta_per_pct": -0.099}})


def test_override_tables_are_checked():
    for bad, needle in (([1], "expected tables of sections"), ({"nosuch": {}}, "unknown section"),
                        ({"device": 3}, "must be a table"), ({"device": {"x": 1}}, "unknown key"),
                        ({"design": {"controller": ["model-based"], "controllers": []}},
                         "give one of them")):
        with pytest.raises(ParameterError) as exc:
            ParamSet().replace(bad)
        assert needle in str(exc.value)
