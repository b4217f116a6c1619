"""Tests of the one run description (bws_mj.runspec.RunSpec): its JSON reads back equal, a
run reruns from the description its metrics.json records bit for bit (`bws simulate
--spec`), its key changes with the seed and with every parameter, the command line and a
campaign point make the same description of the same options, and a bad --spec is refused
(exit 2) with the field named."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bws_mj import cli, mcap as M
from bws_mj.params import ParamSet, load_params
from bws_mj.results import read_timeseries
from bws_mj.runspec import RunSpec, RunSpecError, load_spec
from bws_mj.scenarios import Scenario
from bws_mj.sweep.options import spec_from_options


def _spec() -> RunSpec:
    params = load_params("rate_2khz").replace({"torso": {"amplitude_m": 0.012}})
    return RunSpec.of(params, Scenario("sigmoid", "partial", 0.5, window_start_s=0.1),
                      "force-integral", plant="mujoco",
                      plant_options={"force_noise": True, "rope": "sectioned", "seed": 5},
                      control_rate_hz=2000.0, log_rate_hz=500.0, viz_rate_hz=30.0, mcap=False,
                      supervisor="fall-arrest", params_source="rate_2khz",
                      notes={"design_overridden": False})


def test_json_reads_back_an_equal_description():
    spec = _spec()
    assert spec.seed == 5 and "seed" not in spec.plant_options  # of() moves it
    again = RunSpec.from_json(spec.to_json())
    assert again == spec
    assert again.key() == spec.key()
    assert RunSpec.from_json(RunSpec.of(ParamSet(), Scenario()).to_json()) == RunSpec.of(
        ParamSet(), Scenario())


def test_a_description_with_an_object_has_no_json():
    from controllers import make_controller

    spec = RunSpec.of(ParamSet(), Scenario(), make_controller("model-based", ParamSet(), 1e-3))
    with pytest.raises(RunSpecError, match="controller is an object"):
        spec.to_json()


def test_the_key_changes_with_the_seed_and_every_parameter():
    spec = RunSpec.of(ParamSet(), Scenario(duration_s=1.0), "model-based", plant="mujoco")
    keys = {spec.key()}
    for changed in (spec.with_(seed=1), spec.with_(control_rate_hz=1e4),
                    spec.with_(log_rate_hz=500.0), spec.with_(plant_options={"fall": True}),
                    spec.with_(scenario=Scenario(duration_s=1.5)),
                    spec.with_(controller="adaptive")):
        keys.add(changed.key())
    assert len(keys) == 7
    n = 0
    for section, fields in ParamSet().to_dict().items():
        for name, value in fields.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                continue
            try:
                params = ParamSet().replace({section: {name: value * 1.5 + 1}})
            except Exception:  # noqa: BLE001, S112 - a value its field refuses: not an override
                continue
            key = spec.with_(params=params).key()
            assert key not in keys, f"{section}.{name}"
            keys.add(key)
            n += 1
    assert n > 100


def test_a_campaign_points_key_changes_with_its_seed_and_each_override():
    from bws_mj.sweep.spec import campaign_from_dict

    def points(seed: int, extra: dict) -> list:
        data = {"campaign": {"seed": 1}, "scenario": {"duration": 0.2, "seed": seed},
                "set": {"reference.constant_window_start_s": 0.1, **extra},
                "axis": [{"name": "torso.amplitude_m", "values": [0.004, 0.012]}]}
        return [p.key for p in campaign_from_dict(data).points]

    base = points(3, {})
    assert len(set(base)) == 2
    assert set(base).isdisjoint(points(4, {}))
    assert set(base).isdisjoint(points(3, {"device.rope_stiffness_n_per_m": 9e5}))
    assert set(base).isdisjoint(points(3, {"reference.constant_force_n": 280.0}))


@pytest.mark.parametrize("argv", [
    ["--params", "rate_2khz", "--controller", "model-based", "--duration", "0.7"],
    ["--plant", "mujoco", "--params", "rate_2khz", "--force-noise", "--no-rope-slack",
     "--rope", "sectioned", "--seed", "9", "--log-rate", "250", "--substeps", "4"],
])
def test_the_command_line_and_a_campaign_point_make_the_same_description(argv):
    from bws_mj.commands.common import spec_from_args
    from bws_mj.sweep.options import OPTIONS, flag_of

    args = cli.build_parser().parse_args(["simulate", *argv, "--out", "x"])
    options, i = {}, 0
    by_flag = {flag_of(k): k for k in OPTIONS}
    while i < len(argv):
        key = by_flag[argv[i]]
        if OPTIONS[key].kind == "switch":
            options[key], i = True, i + 1
        else:
            v = argv[i + 1]
            options[key] = (float(v) if OPTIONS[key].kind == "rate" else
                            int(v) if OPTIONS[key].kind == "int" else v)
            i += 2
    assert spec_from_args(args, mcap=False) == spec_from_options(options)[0]


def _run(tmp_path, name: str, *argv: str) -> int:
    return cli.main(["simulate", *argv, "--out", str(tmp_path / name), "--deterministic"])


@pytest.mark.parametrize("argv", [
    ["--params", "adaptive_2khz", "--controller", "adaptive-force-integral", "--duration",
     "0.6", "--reference", "sigmoid", "--log-rate", "700"],
    ["--plant", "mujoco", "--params", "rate_2khz", "--force-noise", "--seed", "11",
     "--duration", "0.3", "--no-mcap"],
])
def test_a_run_reruns_bit_identical_from_its_recorded_description(tmp_path, argv):
    assert _run(tmp_path, "a", *argv) in (0, 3)
    a = tmp_path / "a"
    spec = load_spec(a / "metrics.json")
    assert spec == RunSpec.from_dict(json.loads((a / "metrics.json").read_text())["spec"])
    assert _run(tmp_path, "b", "--spec", str(a / "metrics.json")) in (0, 3)
    b = tmp_path / "b"
    assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()
    ta, tb = read_timeseries(a / "timeseries.csv"), read_timeseries(b / "timeseries.csv")
    assert all(np.array_equal(ta[c], tb[c]) for c in ta) and len(ta["t_s"]) > 100
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    assert ma["spec"] == mb["spec"]
    for k in ("rms_force_error_N", "max_abs_torque_Nm", "min_rope_force_N", "verdict"):
        assert ma[k] == mb[k], k
    if "--no-mcap" not in argv:  # the MCAP file records the same description
        info = M.read_info(f"{a}/run.mcap")
        assert json.loads(info.metadata["bws.spec"]["json"]) == ma["spec"]
    # a description file of its own (RunSpec.to_json) reruns the same
    (tmp_path / "run.json").write_text(spec.to_json(), encoding="utf-8")
    assert _run(tmp_path, "c", "--spec", str(tmp_path / "run.json")) in (0, 3)
    assert (a / "timeseries.csv").read_bytes() == (tmp_path / "c" / "timeseries.csv").read_bytes()


def _bad(tmp_path, text: str | None) -> str:
    path = tmp_path / "bad.json"
    if text is not None:
        path.write_text(text, encoding="utf-8")
    return str(path)


GOOD = json.loads(RunSpec.of(ParamSet(), Scenario(duration_s=0.1)).to_json())
BAD = {
    "missing file": (None, "does not exist"),
    "bad JSON": ("{not json", "not valid JSON"),
    "unknown field": (json.dumps({**GOOD, "speed": 2}), "unknown field 'speed'"),
    "wrong type": (json.dumps({**GOOD, "seed": "seven"}), "field 'seed' is \"seven\""),
    "wrong rate": (json.dumps({**GOOD, "log_rate_hz": True}), "field 'log_rate_hz'"),
    "bad parameter": (json.dumps({**GOOD, "params": {"device": {"mass": 1}}}), "device.mass"),
    "no params": (json.dumps({k: v for k, v in GOOD.items() if k != "params"}),
                  "field 'params' is missing"),
    "bad scenario": (json.dumps({**GOOD, "scenario": {"reference": "square"}}), "square"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_spec_is_refused_with_exit_2(tmp_path, capsys, case):
    text, needle = BAD[case]
    assert _run(tmp_path, "o", "--spec", _bad(tmp_path, text)) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()


def test_a_spec_with_options_that_describe_the_run_is_refused(tmp_path, capsys):
    path = _bad(tmp_path, json.dumps(GOOD))
    assert _run(tmp_path, "o", "--spec", path, "--duration", "3") == 2
    err = capsys.readouterr().err
    assert "--duration" in err and "--spec" in err
