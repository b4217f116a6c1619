"""Tests of bad input that used to pass silently or mislead (issue 14, first cases): each gets
a message naming what is wrong and what is valid, exit 2, no traceback, no file claiming a
result."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from bws_mj.runspec import RunSpec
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

    chunks = importlib.import_module("bws_mj.loop.chunks")  # the progress of a run in chunks
    monkeypatch.setattr(chunks, "PROGRESS_LINE_S", 0.0)  # "long": a line per chunk
    simulate(RunSpec.of(load_params("rate_2khz"), Scenario("constant", "full", 1.0), "model-based"))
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
    run = simulate(
        RunSpec.of(load_params("rate_2khz"), Scenario("constant", "full", 5.0), "model-based"),
        progress=False,
    )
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


# ---- hostile cases of the verdicts issue that need more than the battery's table --------
SPEC_ONE = '[scenario]\nduration = 0.1\n[[axis]]\nname = "controller"\nvalues = ["model-based"]\n'


@pytest.mark.parametrize("body", [
    ('[[axis]]\nname = "device.rope_stiffness_n_per_m"\n'
    'grid = { start = 1e5, stop = 1e6, num = 1000000000 }\n'),
    ('[campaign]\ndraws = 1000000000\n[[axis]]\nname = "device.rope_stiffness_n_per_m"\n'
    'uniform = { low = 1e5, high = 1e6 }\n'),
    ('[[axis]]\nname = "device.rope_stiffness_n_per_m"\n'
    'grid = { start = 1e5, stop = 1e6, num = 1000 }\n'
    '[[axis]]\nname = "device.spring_stiffness_n_per_m"\n'
    'grid = { start = 1e4, stop = 1e5, num = 1000 }\n'
    '[[axis]]\nname = "seed"\nvalues = [1, 2]\n'),
])
def test_a_huge_sweep_is_refused_from_its_counts_before_any_allocation(tmp_path, body):
    """1e9 points used to allocate 7.2 GB first. Memory is measured (tracemalloc: < 100 MB);
    the time is not (the load decides it): the 60 s bound only detects a hang."""
    import time
    import tracemalloc

    from bws_mj.sweep.spec import SpecError, load_spec

    spec = tmp_path / "s.toml"
    spec.write_text(body)
    tracemalloc.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(SpecError, match="points"):
            load_spec(spec)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 100e6, peak
    assert time.monotonic() - t0 < 60  # hang detector (about 1 ms expected)


def test_an_endpoint_that_is_not_dask_is_refused_without_traceback_or_noise(tmp_path):
    """A local TCP server on a free port that answers HTTP: Dask read its text as a frame
    length (3.07 EiB) and raised, then Client.__del__ printed more."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]
    stop = threading.Event()

    def serve() -> None:
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except OSError:
                continue
            with conn:
                try:
                    conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nhi")
                except OSError:
                    pass

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        spec = tmp_path / "s.toml"
        spec.write_text(SPEC_ONE)
        out = tmp_path / "c"
        proc = run_bws("sweep", str(spec), "--out", str(out), "--scheduler",
                       f"tcp://127.0.0.1:{port}", "--quiet", timeout=120)  # hang detector
    finally:
        stop.set()
        th.join()
        srv.close()
    refused(proc, "is not a Dask scheduler", f"127.0.0.1:{port}")
    assert "Exception ignored" not in proc.stderr and "EiB" not in proc.stderr
    assert not out.exists()  # nothing written for a scheduler that never answered as one


def test_a_campaign_whose_points_all_hit_a_full_disk_says_so_and_exits_4(tmp_path):
    """Under a file-size limit (ulimit -f) every kept point's files hit it."""
    import resource
    import subprocess
    import sys

    spec = tmp_path / "s.toml"
    two = SPEC_ONE.replace('["model-based"]', '["model-based", "adaptive"]')
    spec.write_text(two.replace("[scenario]", "[scenario]\nforce = true"))

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))

    proc = subprocess.run([sys.executable, "-m", "bws_mj.cli", "sweep", str(spec), "--out",
                           str(tmp_path / "c"), "--serial", "--keep", "all", "--quiet"],
                          capture_output=True, text=True, preexec_fn=limit, timeout=300,
                          cwd=ROOT, env={**os.environ, "MUJOCO_GL": "disable"})
    assert proc.returncode == 4, proc.stderr
    assert "all 2 points failed" in proc.stderr and "File too large" in proc.stderr
    assert "is not a column" not in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("rate", [1e-300, 0.5, 1e300, 1e12, float("nan")])
def test_suite_load_refuses_a_control_rate_out_of_range(rate):
    from bws_mj import suite
    from bws_mj.errors import BwsError

    with pytest.raises(BwsError, match=r"control rate.*1\.\.1e\+08"):
        suite.load("hold_force", control_rate_hz=rate)


@pytest.mark.parametrize("kind", ["loop", "dangling"])
def test_a_symlink_loop_as_out_is_refused_before_the_run(tmp_path, kind):
    a, b = tmp_path / "a", tmp_path / "b"
    if kind == "loop":
        a.symlink_to(b)
        b.symlink_to(a)
    else:
        a.symlink_to(tmp_path / "nothing")
    proc = run_bws("simulate", "--duration", "0.01", "--out", str(a))
    refused(proc, "--out", "loop of symbolic links" if kind == "loop" else "link to nothing")
    made = ["a", "b"] if kind == "loop" else ["a"]
    assert sorted(p.name for p in tmp_path.iterdir()) == made


def test_deterministic_runs_are_the_same_bytes_whatever_out_and_the_working_directory(tmp_path):
    """--deterministic: the run id hashes the run, not --out; the recorded command line has
    OUT for --out's value. Two folders, two working directories, one relative --out."""
    (tmp_path / "w1").mkdir()
    (tmp_path / "w2" / "deeper").mkdir(parents=True)
    argv = ("simulate", "--params", "rate_2khz", "--duration", "0.2", "--deterministic")
    env = {k: v for k, v in os.environ.items() if k != "SOURCE_DATE_EPOCH"}
    env["PYTHONPATH"] = str(ROOT)
    a = run_bws(*argv, "--out", str(tmp_path / "w1" / "first"), cwd=tmp_path / "w1", env=env)
    b = run_bws(*argv, "--out", "../second", cwd=tmp_path / "w2" / "deeper", env=env)
    assert a.returncode == 0 and b.returncode == 0, (a.stderr, b.stderr)
    one, two = tmp_path / "w1" / "first", tmp_path / "w2" / "second"
    names = sorted(p.name for p in one.iterdir())
    assert names == sorted(p.name for p in two.iterdir())
    assert {"metrics.json", "manifest.json", "timeseries.csv", "run.mcap"} <= set(names)
    for n in names:
        assert (one / n).read_bytes() == (two / n).read_bytes(), n
    from bws_mj.mcap import read_info

    run = read_info(one / "run.mcap").metadata["bws.run"]
    assert "--out OUT" in run["command_line"] and str(tmp_path) not in run["command_line"]
