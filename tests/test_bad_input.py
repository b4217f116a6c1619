"""Tests of bad input that used to pass silently or mislead (issue 14, first cases): each gets
a message naming what is wrong and what is valid, exit 2, no traceback, no file claiming a
result."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from tests.conftest import run_bws

ROOT = Path(__file__).resolve().parents[1]


def refused(proc, *needles: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    for n in needles:
        assert n in proc.stderr, (n, proc.stderr)


@pytest.mark.parametrize("flags", [["--friction"], ["--force-noise", "--measurement-delay"],
                                   ["--substeps", "3"], ["--no-rope-slack"]])
def test_effect_switches_on_the_lumped_plant_are_refused(tmp_path, flags):
    out = tmp_path / "run"
    proc = run_bws("simulate", "--duration", "0.01", *flags, "--out", str(out))
    refused(proc, flags[0], "apply to --plant mujoco only")
    assert not (out / "metrics.json").exists()


def test_an_empty_out_is_refused(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # this checkout, run from another directory
    proc = run_bws("simulate", "--duration", "0.01", "--out", "", cwd=tmp_path, env=env)
    refused(proc, "--out", "empty")
    assert list(tmp_path.iterdir()) == []  # nothing written into the working directory


@pytest.mark.parametrize("what,needle", [("dir", "is a directory"), ("/dev/null", "not a regular file")])
def test_params_that_are_not_files_say_what_they_are(tmp_path, what, needle):
    path = str(tmp_path) if what == "dir" else what
    proc = run_bws("simulate", "--duration", "0.01", "--params", path, "--out", str(tmp_path / "o"))
    refused(proc, needle, "expected a TOML file")


def test_a_torso_amplitude_beyond_walking_is_refused(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[torso]\namplitude_m = 10.0\n")
    proc = run_bws("simulate", "--params", str(f), "--out", str(tmp_path / "o"))
    refused(proc, "torso.amplitude_m = 10 m", "torso.max_amplitude_m")


@pytest.mark.parametrize("duration", ["1e30", "1e6"])
def test_a_log_that_cannot_fit_is_refused_before_the_run(tmp_path, duration):
    out = tmp_path / "o"
    proc = run_bws("simulate", "--duration", duration, "--out", str(out))
    refused(proc, "max_output_bytes", "--duration at most", "--log-rate at most")
    assert not (out / "metrics.json").exists()


@pytest.mark.parametrize("asked,used", [(300.0, 2000 / 7), (5000.0, 2000.0), (1000.0, 1000.0)])
def test_the_log_rate_recorded_is_the_rate_of_the_rows(tmp_path, asked, used):
    out = tmp_path / "o"
    proc = run_bws("simulate", "--params", "rate_2khz", "--duration", "0.2", "--log-rate", str(asked),
                   "--no-mcap", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["log_rate_hz"] == pytest.approx(used, rel=1e-12)
    assert m["plant_options"]["log_rate_hz"] == pytest.approx(used, rel=1e-12)
    rows = (out / "timeseries.csv").read_text().splitlines()[1:]
    t = [float(r.split(",")[0]) for r in rows[:3]]
    assert t[1] - t[0] == pytest.approx(1.0 / used, rel=1e-9)  # the rows really are at that rate
    if used != asked:
        assert m["log_rate_requested_hz"] == asked
        assert "recorded as log_rate_hz" in proc.stderr
    else:
        assert "log_rate_requested_hz" not in m


@pytest.fixture(scope="module")
def a_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    proc = run_bws("simulate", "--params", "rate_2khz", "--duration", "1", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return out / "run.mcap"


def test_export_into_a_file_names_csv(tmp_path, a_run):
    f = tmp_path / "not_a_dir"
    f.write_text("x")
    refused(run_bws("export", str(a_run), "--csv", str(f)), "--csv", "is not a directory")


def test_inspect_finds_a_damaged_chunk_in_a_complete_file(tmp_path, a_run):
    assert run_bws("inspect", str(a_run)).returncode == 0
    bad = tmp_path / "bad.mcap"
    shutil.copy(a_run, bad)
    data = bytearray(bad.read_bytes())
    i = len(data) // 3  # inside a chunk: the footer and summary at the end stay whole
    data[i] ^= 0xFF
    data[i + 1] ^= 0xFF
    bad.write_bytes(bytes(data))
    proc = run_bws("inspect", str(bad))
    refused(proc, "damaged MCAP file", "reading its chunks stops at")
    assert "state: complete" not in proc.stdout


@pytest.mark.parametrize("delay_s", [0.4, 1.0])
def test_sigint_during_start_up_is_a_clean_exit(tmp_path, delay_s):
    # Early on, the command is importing its libraries (numba, MuJoCo) or has just begun the
    # run: either way exit 130 and no traceback.
    import signal
    import subprocess
    import sys
    import time

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-m", "bws_mj.cli", "simulate", "--plant", "mujoco", "--params",
         "rate_2khz", "--duration", "30", "--out", str(tmp_path / "o")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    time.sleep(delay_s)
    child.send_signal(signal.SIGINT)
    out, err = child.communicate(timeout=120)
    # 130, never -2: CPython ends a `python -m` process by SIGINT where the interrupt once left
    # a string exec (a dataclass built inside an import), unless bws clears that record.
    assert child.returncode == 130, err
    assert "Traceback" not in err
    assert "interrupted" in out + err


def test_the_bws_process_loads_no_glfw_unless_it_is_the_viewer(tmp_path, monkeypatch):
    # GLFW's import runs a Python child on pipes (its library's version) whose traceback reached
    # bws's stderr when a signal ended bws's start-up: only the viewer draws in this process.
    import subprocess
    import sys

    from bws_mj import cli

    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"} | {"PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "bws_mj.cli", "simulate", "--plant",
                        "mujoco", "--params", "rate_2khz", "--duration", "0.05", "--out",
                        str(tmp_path / "o")], env=env, cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    imported = {ln.rsplit("|", 1)[-1].strip() for ln in r.stderr.splitlines() if ln.startswith("import time:")}
    assert "mujoco" in imported and "glfw" not in imported
    for argv, user, expect in [(["viewer"], None, None), (["--version"], None, "disable"),
                               (["simulate", "--plant", "mujoco"], "egl", "egl")]:
        monkeypatch.setattr(cli, "_GL_DISABLED_BY_BWS", False)
        if user is None:
            monkeypatch.delenv("MUJOCO_GL", raising=False)
        else:
            monkeypatch.setenv("MUJOCO_GL", user)
        cli._no_gl_in_this_process(argv)
        assert os.environ.get("MUJOCO_GL") == expect, argv
        assert cli._GL_DISABLED_BY_BWS == (user is None and expect is not None)


def test_a_long_run_without_a_terminal_prints_progress_lines(monkeypatch, capsys):
    import importlib

    from bws_mj.loop import simulate
    from bws_mj.params import load_params
    from bws_mj.scenarios import Scenario

    simulate_module = importlib.import_module("bws_mj.loop.simulate")  # the module, not the function
    monkeypatch.setattr(simulate_module, "PROGRESS_LINE_S", 0.0)  # "long": a line per chunk
    simulate(load_params("rate_2khz"), Scenario("constant", "full", 1.0), "model-based")
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("bws: model-based on lumped:")]
    assert len(lines) == 4  # 4 chunks of 0.25 s
    assert "1 of 1 s simulated (100 %)" in lines[-1]


def test_source_date_epoch_gives_byte_identical_reruns(tmp_path):
    env = {**os.environ, "SOURCE_DATE_EPOCH": "1700000000"}
    out = tmp_path / "run"
    argv = ("simulate", "--plant", "mujoco", "--params", "rate_2khz", "--force-noise", "--seed", "4",
            "--duration", "0.3", "--out", str(out))
    files = ("metrics.json", "timeseries.csv", "run.mcap")
    first = {}
    for _ in range(2):
        proc = run_bws(*argv, env=env)
        assert proc.returncode == 0, proc.stderr
        if not first:
            first = {f: (out / f).read_bytes() for f in files}
            shutil.rmtree(out)
    for f in files:
        assert (out / f).read_bytes() == first[f], f
    m = json.loads(first["metrics.json"])
    assert "wall_time_s" not in m
    from bws_mj.mcap import read_info

    assert read_info(out / "run.mcap").metadata["bws.run"]["created_utc"].startswith("2023-11-14T22:13:20")


def test_a_bad_source_date_epoch_is_refused(tmp_path):
    env = {**os.environ, "SOURCE_DATE_EPOCH": "yesterday"}
    proc = run_bws("simulate", "--duration", "0.01", "--out", str(tmp_path / "o"), env=env)
    refused(proc, "SOURCE_DATE_EPOCH must be a whole number")


@pytest.mark.slow
@pytest.mark.parametrize("gap_s", [0.0, 0.005, 0.02, 0.05])
def test_two_sigints_leave_a_complete_interrupted_run(tmp_path, gap_s):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "o"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen(
        [sys.executable, "-m", "bws_mj.cli", "simulate", "--params", "rate_2khz", "--plant",
         "mujoco", "--duration", "60", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 60
    partial = out.with_name(f"{out.name}.partial-{child.pid}")  # where the run writes
    while not (partial / "run.mcap").exists() and time.monotonic() < deadline:
        time.sleep(0.05)  # the run has begun writing
    time.sleep(0.5)
    child.send_signal(signal.SIGINT)
    time.sleep(gap_s)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=60)
    assert child.returncode in (130, -signal.SIGINT) and "Traceback" not in err, err
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "metrics.json", "run.mcap",
                                                     "timeseries.csv"]
    assert not partial.exists()
    m = json.loads((out / "metrics.json").read_text())
    assert m["ended"] == "interrupted"
    assert run_bws("inspect", str(out / "run.mcap")).returncode == 0  # complete, indexed


@pytest.mark.parametrize("recover", [False, True])
def test_export_only_into_a_new_or_empty_directory(tmp_path, a_run, recover):
    old = tmp_path / "old"
    old.mkdir()
    (old / "metrics.json").write_text('{"ended": "completed", "stable": true}')
    extra = ["--recover"] if recover else []
    refused(run_bws("export", str(a_run), "--csv", str(old), *extra), "is not empty")
    assert (old / "metrics.json").read_text() == '{"ended": "completed", "stable": true}'
    fresh = tmp_path / "fresh"
    assert run_bws("export", str(a_run), "--csv", str(fresh), *extra).returncode == 0
    assert sorted(p.name for p in fresh.iterdir()) == ["metrics.json", "timeseries.csv"]


def test_inside_a_run_signals_are_recorded_and_never_raise():
    import signal

    from bws_mj.interrupts import stop_on_signals

    before = signal.getsignal(signal.SIGINT)
    with stop_on_signals() as stop:
        assert not stop.requested
        signal.raise_signal(signal.SIGINT)  # would raise KeyboardInterrupt outside a run
        signal.raise_signal(signal.SIGTERM)
        signal.raise_signal(signal.SIGHUP)
        assert stop.signals == [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]
    assert signal.getsignal(signal.SIGINT) is before  # the library's run leaves no handler
    with stop_on_signals() as stop:  # a new run starts afresh
        assert not stop.requested


def test_a_signal_while_the_loop_compiles_stops_the_run_after_that_chunk(monkeypatch):
    # numba's compiler calls back into Python through ctypes, which prints and drops an
    # exception raised there: inside a run a signal therefore never raises, it is recorded,
    # and the run stops after the chunk it landed in.
    import importlib
    import signal

    from bws_mj.loop import drivers, simulate
    from bws_mj.params import load_params
    from bws_mj.scenarios import Scenario

    real = drivers.run_compiled_chunk
    calls = []

    def signalled(*args):
        if not calls:
            signal.raise_signal(signal.SIGINT)  # lands in the first chunk
        calls.append(1)
        return real(*args)

    module = importlib.import_module("bws_mj.loop.simulate")  # the module, not the function
    monkeypatch.setattr(module, "run_compiled_chunk", signalled)
    run = simulate(load_params("rate_2khz"), Scenario("constant", "full", 5.0), "model-based",
                   progress=False)
    assert run.metrics["ended"] == "interrupted"
    assert len(calls) == 1 and run.metrics["simulated_s"] == 0.25  # stopped after that chunk


def test_in_the_command_a_study_starts_no_run_after_a_signal():
    import signal

    from bws_mj import interrupts

    old = interrupts.install()
    try:
        interrupts.started()
        with pytest.raises(KeyboardInterrupt):  # between runs: the study stops there
            signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGINT)  # the command is stopping: dropped
        with pytest.raises(KeyboardInterrupt), interrupts.stop_on_signals():
            pytest.fail("a run began after the command took a signal")  # pragma: no cover
        assert interrupts.exit_code() == 130
    finally:
        interrupts.uninstall(old)
        interrupts.RECEIVED.clear()
