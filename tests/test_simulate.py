"""Closed loop: default rate, divergence detection, compiled vs Python loop, CLI end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bws_mj import stability
from bws_mj.loop import BASE_COLUMNS, simulate
from bws_mj.params import ParamSet
from bws_mj.plants.lumped import LumpedPlant
from bws_mj.results import read_timeseries
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from tests.conftest import run_bws


def test_default_rate_is_found_and_stable(params):
    rate = stability.default_control_rate_hz(params)
    fmin = max(stability.minimum_stable_rate_hz(params, c) for c in ("model-based", "adaptive"))
    assert rate >= 2 * fmin
    assert stability.spectral_radius(params, "model-based", rate) < 1
    assert stability.spectral_radius(params, "model-based", 0.9 * fmin) > 1


def test_divergence_stops_early_with_rate_in_message(params):
    r = simulate(
        RunSpec.of(params, Scenario("constant", "full", 5.0), "model-based", control_rate_hz=50e3),
        progress=False,
    )
    m = r.metrics
    assert m["stable"] is False and m["ended"] == "diverged"
    assert m["simulated_s"] < 0.1
    assert "50000 Hz" in m["message"]
    assert len(r.data) >= 1  # what was computed is kept


def test_compiled_loop_equals_python_loop(params):
    sc = Scenario("sigmoid", "partial", 0.02)
    rate = params.design.control_rate_hz
    fast = simulate(
        RunSpec.of(params, sc, "adaptive", control_rate_hz=rate, log_rate_hz=50e3),
        progress=False,
    )
    slow = simulate(
        RunSpec.of(params, sc, "adaptive", plant=LumpedPlant(params.device, 1 / rate),
                   control_rate_hz=rate, log_rate_hz=50e3),
        progress=False,
    )
    assert fast.columns == slow.columns
    np.testing.assert_allclose(fast.data, slow.data, rtol=1e-9, atol=1e-9)


def test_sigmoid_window_and_metrics(params):
    sc = Scenario("sigmoid", "full", 20.0)
    w0, w1 = sc.evaluation_window(params)
    assert w0 == pytest.approx(4.0 + np.log(99) / 2.0)
    assert w1 == pytest.approx(16.0 - np.log(99) / 2.0)
    r = simulate(RunSpec.of(params, sc, "model-based"), progress=False)
    m = r.metrics
    assert m["stable"]
    t, f, fr = r["t_s"], r["force_N"], r["force_ref_N"]
    sel = (t >= w0) & (t <= w1)
    # The compiled metrics see every control period; the 1 kHz log is a subset of them.
    assert np.max(np.abs(f[sel] - fr[sel])) <= m["max_force_error_N"] + 1e-9
    assert m["max_force_error_N"] < 5.0  # full compensation tracks the sigmoid closely


def test_cli_simulate_end_to_end(tmp_path):
    out = tmp_path / "run"
    r = run_bws("simulate", "--plant", "lumped", "--controller", "adaptive", "--compensation", "partial",
                "--reference", "constant", "--duration", "0.2", "--out", str(out), "--no-mcap")
    assert r.returncode == 0, r.stderr
    # No progress bar when stderr is not a terminal: at most the plain progress lines of a
    # run that takes long in wall time (a loaded machine, PROGRESS_LINE_S).
    assert "\r" not in r.stderr
    assert all(ln.startswith("bws: adaptive on lumped: ") for ln in r.stderr.splitlines())
    m = json.loads((out / "metrics.json").read_text())
    for key in ("stable", "control_rate_hz", "max_force_error_N", "rms_force_error_N",
                "min_rope_force_N", "max_abs_torque_Nm", "wall_time_s", "evaluation_window_s"):
        assert key in m
    # The default rate is the rate the Table 1 gains were designed for, and says so.
    assert m["stable"] is True and m["control_rate_hz"] == ParamSet().design.control_rate_hz
    assert "design rate" in m["control_rate_source"] and m["design_overridden"] is False
    assert m["window_empty"] is True and m["max_force_error_N"] is None  # 0.2 s < 5 s
    ts = read_timeseries(out / "timeseries.csv")
    for col in ("t_s", "force_N", "force_ref_N", "motor_angle_rad", "motor_angle_ref_rad", "torque_Nm",
                "torso_z_m", "a_hat_1", "a_hat_8"):
        assert col in ts
    assert len(ts["t_s"]) == 200 and ts["t_s"][1] == pytest.approx(1e-3)


def test_cli_divergence_exit_3_and_files_written(tmp_path):
    out = tmp_path / "div"
    refused = run_bws("simulate", "--duration", "1", "--control-rate", "50000", "--out", str(out))
    assert refused.returncode == 2 and "unstable" in refused.stderr and not out.exists()
    assert "needs at least 218" in refused.stderr  # the minimum stable rate, bws stability
    r = run_bws("simulate", "--duration", "1", "--control-rate", "50000", "--out", str(out),
                "--no-mcap", "--force")
    assert r.returncode == 3
    assert "50000 Hz" in r.stderr and "Traceback" not in r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["stable"] is False and m["design_overridden"] is True
    assert set(BASE_COLUMNS) <= set(read_timeseries(out / "timeseries.csv"))


@pytest.mark.parametrize("args,needle", [
    (["--duration", "-1"], "finite number > 0"),
    (["--duration", "nan"], "finite number > 0"),
    (["--control-rate", "0"], "finite number > 0"),
    (["--controller", "pid"], "invalid choice"),
])
def test_cli_bad_options_exit_2(tmp_path, args, needle):
    r = run_bws("simulate", *args, "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr


def test_out_is_a_file_gives_clear_error(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    r = run_bws("simulate", "--duration", "0.01", "--out", str(f), "--no-mcap")
    assert r.returncode == 2 and "not a directory" in r.stderr
