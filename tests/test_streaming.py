"""Rows streamed to disk in flat memory (issue 14, item 2): a streamed run writes the bytes
an in-memory one writes, memory does not grow with simulated time, and the estimate of a
run's files is checked before it starts (refused where they cannot fit)."""

from __future__ import annotations

import importlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bws_mj import cli, estimate
from bws_mj.loop import simulate
from bws_mj.params import ParamSet, load_params
from bws_mj.rundir import verify_manifest
from bws_mj.runner import run_and_save
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

simulate_mod = importlib.import_module("bws_mj.loop.simulate")
ROOT = Path(__file__).resolve().parents[1]
FILES = ("timeseries.csv", "run.mcap", "metrics.json", "manifest.json")


def _pair(tmp_path, monkeypatch, *, params, scenario, controller, **kw):
    """Returns (kept, streamed) results of one run saved twice under --deterministic."""
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    out = {}
    spec = RunSpec.of(params, scenario, controller, **kw)
    for keep in (True, False):
        d = tmp_path / ("kept" if keep else "streamed") / "run"
        out[keep] = (run_and_save(spec, out=d, keep_data=keep, progress=False,
                                  argv=["bws", "t"]), d)
    return out[True], out[False]


CASES = {
    "lumped": {"params": "rate_2khz", "controller": "model-based", "duration_s": 1.3},
    # log every 3rd period: rows do not fall on chunk boundaries
    "adaptive-odd-log": {"params": "adaptive_2khz", "controller": "adaptive-force-integral",
                             "duration_s": 1.1, "log_rate_hz": 650.0},
    # just below the gains' minimum stable rate (1719 Hz): diverges after a few chunks
    "diverged": {"params": "rate_2khz", "controller": "model-based", "duration_s": 2.0,
                     "control_rate_hz": 1700.0},
    "mujoco": {"params": None, "controller": "model-based", "duration_s": 0.3, "plant": "mujoco",
                   "log_rate_hz": 500.0},
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_streamed_run_writes_the_bytes_of_an_in_memory_one(tmp_path, monkeypatch, case):
    c = dict(CASES[case])
    params = load_params(c.pop("params"))
    scenario = Scenario(duration_s=c.pop("duration_s"))
    (kept, kdir), (streamed, sdir) = _pair(tmp_path, monkeypatch, params=params,
                                           scenario=scenario, **c)
    assert kept.data_kept and not streamed.data_kept
    assert streamed.data.shape[0] == 0
    assert streamed.n_rows == kept.n_rows == kept.data.shape[0] > 100
    if case == "diverged":
        assert kept.metrics["ended"] == streamed.metrics["ended"] == "diverged"
    for f in FILES:
        assert (kdir / f).read_bytes() == (sdir / f).read_bytes(), f
    assert verify_manifest(sdir) == []
    # and the CSV is the one the whole log written at the end gives (the writer of before)
    ref = tmp_path / "savetxt.csv"
    np.savetxt(ref, kept.data, delimiter=",", header=",".join(kept.columns), comments="",
               fmt="%.10g")
    assert ref.read_bytes() == (sdir / "timeseries.csv").read_bytes()
    with pytest.raises(Exception, match="streamed to its files"):
        streamed.column("force_N")


def test_the_chunk_buffers_give_the_rows_of_the_whole_log():
    """simulate(keep_data=False) hands on exactly the rows a kept log holds, batch by batch."""
    params = load_params("rate_2khz")
    got: list[np.ndarray] = []
    r = simulate(
        RunSpec.of(params, Scenario(duration_s=2.0), "model-based", log_rate_hz=700.0),
        progress=False, keep_data=False, on_data=lambda cols, rows: got.append(rows.copy()),
    )
    kept = simulate(
        RunSpec.of(params, Scenario(duration_s=2.0), "model-based", log_rate_hz=700.0),
        progress=False,
    )
    assert len(got) > 4 and r.n_rows == kept.n_rows
    assert np.array_equal(np.concatenate(got), kept.data)
    assert r.metrics == {**kept.metrics, "wall_time_s": r.metrics["wall_time_s"]}


def _peak_rss_mb(tmp_path: Path, duration: str) -> float:
    out = tmp_path / f"run{duration}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "bws_mj.cli", "simulate", "--duration", duration, "--no-mcap",
         "--out", str(out)], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    err = proc.stderr.read().decode()
    proc.stderr.close()
    assert os.waitstatus_to_exitcode(status) == 0, err
    rows = len((out / "timeseries.csv").read_text().splitlines()) - 1
    assert rows == round(float(duration) * 1000)
    return usage.ru_maxrss / 1024.0  # kB on Linux


def test_memory_does_not_grow_with_the_simulated_time(tmp_path):
    """Peak RSS of a 120 s run against a 10 s one, each in its own process. A log held in
    memory grows by 110 000 rows x 19 columns x 8 B = 17 MB (and more while it is written:
    +23 MB measured before rows streamed); streamed, the two differ by noise."""
    short = _peak_rss_mb(tmp_path, "10")
    long = _peak_rss_mb(tmp_path, "120")
    assert long - short < 8.0, (short, long)


def _plan(**kw):
    base = {"plant": "lumped", "controller": "model-based", "duration_s": 100.0, "control_rate_hz": 2000.0,
                "log_rate_hz": 1000.0, "n_steps": 200_000, "n_rows": 100_000, "columns": ("a",) * 19,
                "compiled": True, "substeps": None}
    base.update(kw)
    return simulate_mod.RunPlan(**base)


@pytest.mark.parametrize("case", ["lumped", "adaptive-odd-log", "mujoco"])
def test_the_size_estimate_is_near_the_files_written(tmp_path, monkeypatch, case):
    c = dict(CASES[case])
    params = load_params(c.pop("params"))
    c["duration_s"] = 6.0 if case != "mujoco" else 1.0
    scenario = Scenario(duration_s=c.pop("duration_s"))
    plans = []
    out = tmp_path / "run"
    orig = estimate.check_output

    def spy(plan, *a, **k):
        plans.append(plan)
        return orig(plan, *a, **k)

    monkeypatch.setattr(estimate, "check_output", spy)
    run_and_save(RunSpec.of(params, scenario, **c), out=out, progress=False, keep_data=False)
    est = estimate.estimate(plans[0], params=params)
    csv = (out / "timeseries.csv").stat().st_size
    mcap = (out / "run.mcap").stat().st_size
    assert est.n_rows == len((out / "timeseries.csv").read_text().splitlines()) - 1
    assert 0.8 < csv / est.csv_bytes < 1.2, (csv, est.csv_bytes)
    assert 0.7 < mcap / est.mcap_bytes < 1.3, (mcap, est.mcap_bytes)


def test_a_run_over_the_output_limit_is_refused_naming_what_fits(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('[limits]\nmax_output_bytes = 1e6\n')
    out = tmp_path / "o"
    proc = subprocess.run([sys.executable, "-m", "bws_mj.cli", "simulate", "--params", str(f),
                           "--duration", "20", "--out", str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    for needle in ("--duration 20 s", "max_output_bytes = 1 MB", "--duration at most",
                   "--log-rate at most"):
        assert needle in proc.stderr, (needle, proc.stderr)
    assert not out.exists() and not list(tmp_path.glob("o.*"))
    # what it says fits does fit
    said = proc.stderr.split("--duration at most ")[1].split(" s")[0]
    proc = subprocess.run([sys.executable, "-m", "bws_mj.cli", "simulate", "--params", str(f),
                           "--duration", str(float(said) * 0.95), "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr


def test_a_run_over_the_free_disk_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(estimate, "free_bytes", lambda out: (2.0e6, Path(out).parent))
    out = tmp_path / "o"
    code = cli.main(["simulate", "--params", "rate_2khz", "--duration", "60", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "2 MB free on the file system" in err and "--duration at most" in err
    assert "another --out" in err and not out.exists()


@pytest.mark.parametrize("bad", ["-1", "0", '"big"', "nan"])
def test_the_output_limit_is_validated(tmp_path, bad):
    f = tmp_path / "p.toml"
    f.write_text(f"[limits]\nmax_output_bytes = {bad}\n")
    proc = subprocess.run([sys.executable, "-m", "bws_mj.cli", "simulate", "--params", str(f),
                           "--duration", "0.1", "--out", str(tmp_path / "o")], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "limits.max_output_bytes" in proc.stderr, proc.stderr


def test_the_estimate_follows_rows_columns_and_the_scene():
    e = estimate.estimate(_plan())
    assert e.csv_bytes == pytest.approx(100_000 * 19 * estimate.CSV_BYTES_PER_VALUE)
    doubled = estimate.estimate(_plan(n_rows=200_000, log_rate_hz=2000.0))
    assert doubled.total_bytes > 1.9 * e.csv_bytes
    assert estimate.estimate(_plan(), mcap=False).mcap_bytes == 0.0
    # a scene instant goes with a row: never more instants than rows
    slow = estimate.estimate(_plan(log_rate_hz=1.0, n_rows=100), viz_rate_hz=60.0)
    assert slow.mcap_bytes == pytest.approx(estimate.MCAP_FIXED_BYTES + 100 * (
        19 * estimate.MCAP_BYTES_PER_VALUE + estimate.MCAP_BYTES_PER_VIZ["lumped"]))
    room = 1e8
    lr = e.log_rate_that_fits(room)
    fits = estimate.estimate(_plan(log_rate_hz=lr, n_rows=int(lr * 100)))
    assert fits.total_bytes == pytest.approx(room, rel=1e-3)
    mj = estimate.estimate(_plan(plant="mujoco", substeps=10, compiled=True))
    assert mj.wall_s > estimate.estimate(_plan(plant="mujoco", substeps=1)).wall_s


def test_a_long_run_says_its_estimate(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(estimate, "LONG_RUN_WALL_S", 0.0)
    code = cli.main(["simulate", "--params", "rate_2khz", "--duration", "0.3", "--no-mcap",
                     "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 0, err
    line = next(x for x in err.splitlines() if x.startswith("bws: estimate:"))
    assert "300 rows" in line and "timeseries.csv" in line and "wall time" in line


def test_progress_lines_come_on_a_non_terminal_stderr(monkeypatch):
    """Without a terminal, a run says where it is every PROGRESS_LINE_S of wall time (a few
    seconds; shortened here so that a short run shows several)."""
    chunks = importlib.import_module("bws_mj.loop.chunks")  # the progress of a run in chunks
    assert 1.0 <= chunks.PROGRESS_LINE_S <= 10.0
    monkeypatch.setattr(chunks, "PROGRESS_LINE_S", 0.02)
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    simulate(
        RunSpec.of(ParamSet(), Scenario(duration_s=4.0), "model-based"),
        progress=None, keep_data=False, on_data=lambda cols, rows: __import__("time").sleep(0.01),
    )
    lines = [x for x in err.getvalue().splitlines() if "simulated (" in x]
    assert len(lines) >= 3, err.getvalue()
    # The first line may come before there is a rate (the first chunk pays the start).
    assert all(("s left" in x or "estimating the time left" in x) and "of 4 s simulated" in x
               for x in lines)
    assert "about" in lines[-1] and "s left" in lines[-1]
    done = [float(x.split(": ")[2].split(" of")[0]) for x in lines]
    assert done == sorted(done) and done[-1] <= 4.0


def test_a_study_store_keeps_the_rows_that_fit(tmp_path):
    """RunStore keeps the rows of a run that fits [limits] max_log_bytes (the studies read
    them), and streams only, holding none, one that does not."""
    from bws_mj.runner import RunStore

    params = load_params("rate_2khz")
    store = RunStore(tmp_path / "study")
    r = store.run(RunSpec.of(params, Scenario(duration_s=0.5), "model-based"), name="kept")
    assert r.data_kept and len(r["force_N"]) == r.n_rows == 500
    small = params.replace({"limits": {"max_log_bytes": 1e4}})
    r = store.run(RunSpec.of(small, Scenario(duration_s=0.5), "model-based"), name="streamed")
    assert not r.data_kept and r.n_rows == 500
    saved = json.loads((tmp_path / "study" / "002_streamed" / "metrics.json").read_text())
    assert saved["ended"] == "completed"
    assert len((tmp_path / "study" / "002_streamed" / "timeseries.csv").read_text().splitlines()) == 501


def test_a_run_estimated_to_take_too_long_is_refused(tmp_path, capsys):
    f = tmp_path / "p.toml"
    f.write_text("[limits]\nmax_wall_s = 20\n")
    code = cli.main(["simulate", "--params", str(f), "--duration", "3600", "--out",
                     str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "max_wall_s = 20 s" in err and "--duration at most" in err and "of wall time" in err
    said = float(err.split("--duration at most ")[1].split(" s")[0])
    rate = simulate_mod.default_rate_hz(ParamSet(), "model-based")  # the default gains
    plan = _plan(duration_s=said, control_rate_hz=rate, n_steps=int(said * rate),
                 n_rows=int(said * 1000))
    assert estimate.estimate(plan, params=ParamSet()).wall_s == pytest.approx(20.0, rel=0.01)
    assert not (tmp_path / "o").exists()
