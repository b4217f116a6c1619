"""Tests of the MCAP run log: round trips, Foxglove schemas, metadata, ends of a run, errors."""

from __future__ import annotations

import base64
import json
import math
import re
import subprocess
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from bws_mj import __version__, cli, mcap as M
from bws_mj.errors import McapError
from bws_mj.loop import LOG_COLUMNS, simulate
from bws_mj.mcap import provenance, writer
from bws_mj.params import ParamSet
from bws_mj.runner import run_and_save
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

PARAMS = ParamSet()
SHORT = Scenario("sigmoid", "none", 0.6)  # 600 rows at 1 kHz, 3 batches of simulate


def _log_run(path, controller="adaptive", scenario=SHORT, **kw):
    with M.RunLogger(
        path,
        params=PARAMS,
        scenario=scenario,
        controller=controller,
        plant="lumped",
        argv=["bws", "simulate", "--out", "dir with space"],
        **kw,
    ) as logger:
        result = simulate(
            RunSpec.of(PARAMS, scenario, controller),
            on_rows=logger.on_rows, progress=False,
        )
        logger.finish(result)
    return result


@pytest.fixture(scope="module")
def adaptive_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("mcap") / "run.mcap"
    return path, _log_run(path, "adaptive")


@pytest.fixture(scope="module")
def model_based_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("mcap") / "run.mcap"
    return path, _log_run(path, "model-based")


def _messages(path, topic, **kw):
    return [(t, m) for tp, t, m in M.iter_messages(path, topics=[topic], **kw)]


# -- round trips ---------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["adaptive_run", "model_based_run"])
def test_values_read_back_equal_values_logged(which, request):
    path, result = request.getfixturevalue(which)
    ts = M.read_timeseries(path)
    assert ts.columns == result.columns
    assert ts.data.shape == result.data.shape == (600, len(result.columns))
    np.testing.assert_array_equal(ts.data, result.data)  # exact: repr() floats in JSON
    assert ts.metrics["ended"] == "completed"
    assert ts.metrics["simulated_s"] == result.metrics["simulated_s"]
    assert ts.metrics["max_abs_torque_Nm"] == result.metrics["max_abs_torque_Nm"]


def test_estimates_channel_only_for_the_adaptive_controller(adaptive_run, model_based_run):
    a = M.read_info(adaptive_run[0])
    m = M.read_info(model_based_run[0])
    assert a.channel(M.TOPIC_ESTIMATES).message_count == 600
    assert m.channel(M.TOPIC_ESTIMATES) is None
    est = [msg for _, msg in _messages(adaptive_run[0], M.TOPIC_ESTIMATES)]
    final = [est[-1][f"a_hat_{i}"] for i in range(1, 9)]
    assert final == adaptive_run[1].data[-1, -8:].tolist()


def test_log_time_is_sim_time_and_every_message_has_its_timestamp(adaptive_run):
    path, result = adaptive_run
    t_s = result.column("t_s")
    info = M.read_info(path)
    zero = info.log_time_zero_ns  # the run's creation time: a real timeline
    created = datetime.fromisoformat(info.metadata["bws.run"]["created_utc"]).timestamp()
    assert abs(zero / 1e9 - created) < 2.0
    for topic in M.SERIES_TOPICS:
        msgs = _messages(path, topic)
        assert len(msgs) == len(t_s)
        for (log_ns, msg), t in zip(msgs, t_s):
            assert log_ns == zero + round(t * 1e9)
            assert msg["timestamp"] == {"sec": log_ns // 10**9, "nsec": log_ns % 10**9}
    ((log_ns, _),) = _messages(path, M.TOPIC_METRICS)
    assert log_ns == zero + round(result.metrics["simulated_s"] * 1e9)


def test_export_writes_the_logged_columns(adaptive_run, tmp_path, capsys):
    path, result = adaptive_run
    assert cli.main(["export", str(path), "--csv", str(tmp_path / "csv")]) == 0
    csv = tmp_path / "csv" / "timeseries.csv"
    header = csv.read_text().splitlines()[0].split(",")
    assert tuple(header) == result.columns
    np.testing.assert_array_equal(np.loadtxt(csv, delimiter=",", skiprows=1), result.data)
    metrics = json.loads((tmp_path / "csv" / "metrics.json").read_text())
    assert (
        metrics["ended"] == "completed"
        and metrics["control_steps"] == result.metrics["control_steps"]
    )
    assert f"600 rows x {len(result.columns)} columns" in capsys.readouterr().out


def test_run_and_save_mcap_matches_timeseries_csv(tmp_path):
    from bws_mj.results import read_timeseries

    result = run_and_save(
        RunSpec.of(PARAMS, SHORT, "model-based"),
        out=tmp_path, argv=["bws", "test"], progress=False,
    )
    ts = M.read_timeseries(tmp_path / "run.mcap")
    csv = read_timeseries(tmp_path / "timeseries.csv")
    assert tuple(csv) == ts.columns == result.columns
    for j, c in enumerate(ts.columns):
        np.testing.assert_allclose(ts.data[:, j], csv[c], rtol=1e-9, atol=1e-300)  # csv: %.10g


def test_non_finite_values_are_left_out_of_the_json_and_nan_back(tmp_path):
    path = tmp_path / "nan.mcap"
    rows = np.zeros((3, len(LOG_COLUMNS)))
    rows[:, 0] = [0.0, 0.001, 0.002]
    rows[1, LOG_COLUMNS.index("force_N")] = np.nan
    rows[2, LOG_COLUMNS.index("torque_Nm")] = np.inf
    with M.RunLogger(
        path, params=PARAMS, scenario=SHORT, controller="adaptive", plant="lumped", argv=[]
    ) as logger:
        logger.on_rows(rows)
    raw = [m for _, m in _messages(path, M.TOPIC_STATE)]
    assert "force_N" not in raw[1] and raw[0]["force_N"] == 0.0  # no null where a number is due
    (ctl,) = [m for _, m in _messages(path, M.TOPIC_CONTROL)][2:]
    assert "torque_Nm" not in ctl and "torque_pd_Nm" in ctl
    ts = M.read_timeseries(path)
    assert math.isnan(ts.column("force_N")[1]) and math.isnan(ts.column("torque_Nm")[2])
    finite = np.isfinite(rows[:, : len(ts.columns)])
    np.testing.assert_array_equal(ts.data[finite], rows[:, : len(ts.columns)][finite])


# -- what Foxglove reads -----------------------------------------------------------------
def _schemas(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return {ch.topic: (summary.schemas[ch.schema_id], ch) for ch in summary.channels.values()}


def test_channels_have_json_schemas_foxglove_reads(adaptive_run):
    path, _ = adaptive_run
    schemas = _schemas(path)
    expected = {c.topic: c.schema_name for c in M.SERIES_CHANNELS} | {
        M.TOPIC_METRICS: "bws.Metrics", M.TOPIC_EVENTS: "foxglove.Log",
        M.TOPIC_RUNNING: "bws.RunningMetrics",
    }
    assert {t: s.name for t, (s, _) in schemas.items()} == expected
    for topic, (schema, channel) in schemas.items():
        assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
        doc = json.loads(schema.data)
        assert doc["title"] == schema.name and doc["type"] == "object"
        ts = doc["properties"]["timestamp"]
        assert ts["type"] == "object"
        assert {k: v["type"] for k, v in ts["properties"].items()} == {
            "sec": "integer",
            "nsec": "integer",
        }
        if topic in (M.TOPIC_METRICS, M.TOPIC_EVENTS, M.TOPIC_RUNNING):
            continue
        ((_, msg),) = _messages(path, topic)[:1]
        assert set(msg) == set(doc["properties"])  # every field declared, every declared field sent
        assert all(doc["properties"][k]["type"] == "number" for k in msg if k != "timestamp")


def test_file_is_chunked_compressed_and_indexed(adaptive_run):
    from mcap.reader import make_reader

    path, _ = adaptive_run
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) >= 3  # at least one chunk per batch of simulate
    assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
    for ci in summary.chunk_indexes:
        assert ci.message_index_offsets  # Foxglove seeks through these
        assert ci.uncompressed_size <= M.CHUNK_SIZE_BYTES + 4096
    # Seeking by time reads only matching chunks and gives their messages.
    at = M.read_info(path).log_time_zero_ns + 300_000_000
    with open(path, "rb") as f:
        got = [
            m.log_time
            for _, _, m in make_reader(f).iter_messages(
                topics=[M.TOPIC_STATE], starting_at=at, ending_at=at
            )
        ]
    assert got == [at]


# -- metadata ------------------------------------------------------------------------------
def test_metadata_records_parameters_scenario_version_commit_and_command_line(adaptive_run):
    path, _ = adaptive_run
    md = M.read_info(path).metadata
    assert set(md) == {"bws.run", "bws.parameters", "bws.scenario", "bws.plant_options", "bws.end"}
    run = md["bws.run"]
    assert run["bws_mj_version"] == __version__
    assert run["git_commit"] == _checkout_commit()
    assert run["command_line"] == "bws simulate --out 'dir with space'"
    assert json.loads(run["argv_json"]) == ["bws", "simulate", "--out", "dir with space"]
    assert run["controller"] == "adaptive" and run["plant"] == "lumped"
    params = {}
    for key, value in md["bws.parameters"].items():
        section, name = key.split(".")
        params.setdefault(section, {})[name] = json.loads(value)
    assert params == PARAMS.to_dict()
    scen = {k: json.loads(v) for k, v in md["bws.scenario"].items()}
    assert (scen["reference"], scen["compensation"], scen["duration_s"]) == ("sigmoid", "none", 0.6)
    assert md["bws.end"]["ended"] == "completed"


def _git(*args: str) -> subprocess.CompletedProcess | None:
    """Returns git's answer in the folder of the bws_mj.mcap code under test; None: no git."""
    src = Path(provenance.__file__).resolve().parent
    try:
        return subprocess.run(
            ["git", "--no-optional-locks", *args],
            cwd=src,
            capture_output=True,
            text=True,
            check=False,
        )
    except FileNotFoundError:
        return None


def _checkout_commit() -> str:
    """Returns the commit of the checkout that holds the code, as git tells it.

    HEAD, with "-dirty" where tracked files differ from it (``git diff --quiet HEAD``),
    or the documented fallback "unknown" outside a git checkout.
    """
    head = _git("rev-parse", "--verify", "HEAD")
    if head is None or head.returncode != 0:
        return provenance.UNKNOWN_COMMIT
    commit = head.stdout.strip()
    assert re.fullmatch(r"[0-9a-f]{40}", commit), commit
    diff = _git("diff", "--quiet", "HEAD", "--")
    assert diff is not None and diff.returncode in (0, 1), diff
    return commit + ("-dirty" if diff.returncode == 1 else "")


def test_plant_options_are_recorded(tmp_path):
    path = tmp_path / "opts.mcap"
    with M.RunLogger(
        path,
        params=PARAMS,
        scenario=SHORT,
        controller="model-based",
        plant="mujoco",
        plant_options={"seed": 3, "noise": True, "backlash_rad": 0.01},
        argv=[],
    ):
        pass
    md = M.read_info(path).metadata
    assert {k: json.loads(v) for k, v in md["bws.plant_options"].items()} == {
        "seed": 3,
        "noise": True,
        "backlash_rad": 0.01,
    }


def test_git_commit_is_unknown_without_git(monkeypatch):
    def no_git(*a, **k):
        raise FileNotFoundError("git")

    monkeypatch.setattr(provenance.subprocess, "run", no_git)
    assert M.git_commit() == "unknown"


def test_exception_in_the_run_still_closes_a_readable_file(tmp_path):
    path = tmp_path / "err.mcap"
    rows = np.zeros((5, len(LOG_COLUMNS)))
    rows[:, 0] = np.arange(5) * 1e-3
    logger = M.RunLogger(
        path, params=PARAMS, scenario=SHORT, controller="adaptive", plant="lumped", argv=[]
    )
    with pytest.raises(RuntimeError, match="boom"), logger:
        logger.on_rows(rows)
        raise RuntimeError("boom")
    info = M.read_info(path)
    assert info.complete and info.ended == "error" and "boom" in info.metadata["bws.end"]["message"]
    assert info.channel(M.TOPIC_STATE).message_count == 5
    ((_, metrics),) = _messages(path, M.TOPIC_METRICS)
    assert metrics["ended"] == "error" and metrics["simulated_s"] == 0.004


def test_keyboard_interrupt_is_recorded_as_interrupted(tmp_path):
    path = tmp_path / "int.mcap"
    logger = M.RunLogger(
        path, params=PARAMS, scenario=SHORT, controller="adaptive", plant="lumped", argv=[]
    )
    with pytest.raises(KeyboardInterrupt), logger:
        raise KeyboardInterrupt
    assert M.read_info(path).ended == "interrupted"


def test_diverged_run_is_readable_and_says_so(tmp_path):
    path = tmp_path / "div.mcap"
    with M.RunLogger(
        path, params=PARAMS, scenario=SHORT, controller="model-based", plant="lumped", argv=[]
    ) as logger:
        result = simulate(
            RunSpec.of(PARAMS, SHORT, "model-based", control_rate_hz=150_000.0),
            on_rows=logger.on_rows, progress=False,
        )
        logger.finish(result)
    assert result.metrics["ended"] == "diverged"
    ts = M.read_timeseries(path)
    assert ts.info.ended == "diverged" and ts.metrics["ended"] == "diverged"
    assert "diverged" in ts.metrics["message"]
    np.testing.assert_array_equal(ts.data, result.data)


# -- bad files -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "content", [b"", b"hello world, not mcap", b"\x89PNG\r\n\x1a\n" + bytes(100)]
)
@pytest.mark.parametrize("command", ["inspect", "export"])
def test_not_mcap_gives_a_clear_error_and_exit_2(tmp_path, capsys, content, command):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    extra = ["--csv", str(tmp_path / "out")] if command == "export" else []
    assert cli.main([command, str(bad), *extra]) == 2
    err = capsys.readouterr().err
    assert "is not an MCAP file" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_missing_file_and_directory_give_exit_2(tmp_path, capsys):
    assert cli.main(["inspect", str(tmp_path / "nope.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert cli.main(["inspect", str(tmp_path)]) == 2
    assert "is not a file" in capsys.readouterr().err


@pytest.mark.parametrize("keep", [0.5, 0.7, 0.999])
def test_truncated_file_gives_exit_2_and_recovers_a_prefix(adaptive_run, tmp_path, capsys, keep):
    path, result = adaptive_run
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep)])
    for command in (["inspect", str(cut)], ["export", str(cut), "--csv", str(tmp_path / "x")]):
        assert cli.main(command) == 2
        err = capsys.readouterr().err
        assert "is truncated" in err and "--recover" in err
    with pytest.raises(McapError, match="truncated"):
        M.read_timeseries(cut)
    ts = M.read_timeseries(cut, recover=True)
    assert not ts.info.complete
    n = len(ts.data)
    np.testing.assert_array_equal(ts.data, result.data[:n])  # every row up to the cut
    if keep < 0.9:  # the cut went through the rows
        assert 0 < n < len(result.data) and ts.metrics is None and ts.info.ended == "unknown"
    else:  # only the summary and index are lost
        assert n == len(result.data) and ts.metrics["ended"] == ts.info.ended == "completed"
    assert cli.main(["inspect", str(cut), "--recover"]) == 0
    out = capsys.readouterr().out
    assert "TRUNCATED" in out and "/bws/state" in out


def test_inspect_prints_channels_counts_time_range_and_metadata(adaptive_run, capsys):
    path, _ = adaptive_run
    assert cli.main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "state: complete" in out and "zstd" in out
    assert "time range: 0.000000 s to 0.600000 s" in out
    assert "ended: completed" in out
    for ch in M.SERIES_CHANNELS:
        assert f"{ch.topic}" in out and ch.schema_name in out
    assert "jsonschema/json" in out
    lines = {ln.split()[0]: ln.split() for ln in out.splitlines() if ln.startswith("  /bws/")}
    assert lines["/bws/state"][-1] == "600" and lines["/bws/metrics"][-1] == "1"
    assert f"bws_mj_version = {__version__}" in out
    assert "device.rope_stiffness_n_per_m = 1000000.0" in out
    assert "command_line = bws simulate --out 'dir with space'" in out


# -- bws simulate ----------------------------------------------------------------------------
def test_simulate_writes_run_mcap_unless_no_mcap(tmp_path, capsys, monkeypatch):
    a, b = tmp_path / "a", tmp_path / "b"
    # bws simulate records sys.argv (the process's command line), as the console script sets it.
    monkeypatch.setattr("sys.argv", ["bws", "simulate", "--duration", "0.3", "--out", str(a)])
    assert cli.main(["simulate", "--duration", "0.3", "--out", str(a)]) == 0
    assert cli.main(["simulate", "--duration", "0.3", "--out", str(b), "--no-mcap"]) == 0
    capsys.readouterr()
    assert (a / "run.mcap").is_file() and not (b / "run.mcap").exists()
    info = M.read_info(a / "run.mcap")
    assert info.ended == "completed" and info.channel(M.TOPIC_STATE).message_count == 300
    assert "simulate --duration 0.3" in info.metadata["bws.run"]["command_line"]


def test_a_signal_during_a_write_waits_until_the_batch_is_written(tmp_path, monkeypatch):
    import signal

    path = tmp_path / "sig.mcap"
    rows = np.zeros((250, len(LOG_COLUMNS)))
    rows[:, 0] = np.arange(250) * 1e-3
    def on_term(signum, frame):  # what loop.simulate installs
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        logger = M.RunLogger(
            path,
            params=PARAMS,
            scenario=SHORT,
            controller="adaptive",
            plant="lumped",
            argv=[],
        )
        with pytest.raises(KeyboardInterrupt), logger:
            # as a `kill` landing mid-write, as the batch's messages are handed to the writer
            monkeypatch.setattr(
                logger._writer, "add_records", _signal_once(logger._writer.add_records, 1)
            )
            logger.on_rows(rows)
            pytest.fail("the signal should end the run after the batch")  # pragma: no cover
        assert signal.getsignal(signal.SIGTERM) is on_term  # the run's handler is back
    finally:
        signal.signal(signal.SIGTERM, old)
    info = M.read_info(path)
    assert info.ended == "interrupted"
    assert {info.channel(t).message_count for t in M.SERIES_TOPICS} == {250}  # whole batch


def _signal_once(add, at=100):
    import signal

    state = {"n": 0}

    def wrapped(*a, **k):
        state["n"] += 1
        if state["n"] == at:
            signal.raise_signal(signal.SIGTERM)
        return add(*a, **k)

    return wrapped


def test_everything_on_disk_while_open_is_recoverable(tmp_path, monkeypatch):
    """A copy of the file taken mid-run (as a SIGKILL leaves it) holds every flushed message."""
    monkeypatch.setattr(writer, "FLUSH_INTERVAL_S", 0.0)  # close a chunk after every frame
    path, snap = tmp_path / "live.mcap", tmp_path / "killed.mcap"
    rows = np.zeros((250, len(LOG_COLUMNS)))
    rows[:, 0] = np.arange(250) * 1e-3
    with M.RunLogger(
        path, params=PARAMS, scenario=SHORT, controller="adaptive", plant="mujoco", argv=[]
    ) as logger:
        logger.on_rows(rows)
        for i in range(3):  # after the rows: the file is in log-time order
            logger.log_video_frame(0.25 + 0.04 * i, b"frame%d" % i)
        snap.write_bytes(path.read_bytes())
    with pytest.raises(McapError, match="truncated"):
        M.read_info(snap)
    info = M.read_info(snap, recover=True)
    assert info.channel(M.TOPIC_STATE).message_count == 250
    assert info.channel(M.TOPIC_VIDEO).message_count == 3
    frames = [m for _, m in _messages(snap, M.TOPIC_VIDEO, recover=True)]
    assert [base64.b64decode(f["data"]) for f in frames] == [b"frame0", b"frame1", b"frame2"]


def test_export_of_an_mcap_without_bws_series_is_a_clear_error(tmp_path, capsys):
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(
            "foxglove.CompressedVideo", "jsonschema", json.dumps(M.COMPRESSED_VIDEO_SCHEMA).encode()
        )
        cid = w.register_channel("/camera", "json", sid)
        w.add_message(cid, 0, b'{"format":"h264"}', 0)
        w.finish()
    assert cli.main(["export", str(path), "--csv", str(tmp_path / "csv")]) == 2
    assert "holds no bws time series" in capsys.readouterr().err
    assert cli.main(["inspect", str(path)]) == 0  # any MCAP file can be inspected
    assert "foxglove.CompressedVideo" in capsys.readouterr().out


def test_finish_twice_is_refused(tmp_path):
    with M.RunLogger(
        tmp_path / "f.mcap",
        params=PARAMS,
        scenario=SHORT,
        controller="model-based",
        plant="lumped",
        argv=[],
    ) as logger:
        logger.finish({"ended": "completed", "simulated_s": 0.0})
        with pytest.raises(McapError, match="already ended"):
            logger.finish({"ended": "completed", "simulated_s": 0.0})
    assert M.read_info(tmp_path / "f.mcap").channel(M.TOPIC_METRICS).message_count == 1


def test_every_logged_column_is_on_exactly_one_channel():
    for adaptive in (False, True):
        cols = M.logged_columns(adaptive)
        on = [c for ch in M.channels_for(cols) for c in ch.columns]
        assert sorted(on) == sorted(c for c in cols if c != "t_s")  # once each, none dropped
    chans = M.channels_for(("t_s", "force_N", "new_column_x"))
    assert [(c.topic, c.columns) for c in chans] == [(M.TOPIC_STATE, ("force_N", "new_column_x"))]


@pytest.mark.parametrize("name", ["model-based", "adaptive", "force-integral"])
def test_logged_channels_match_the_controllers_columns(tmp_path, name):
    from controllers import make_controller

    ctrl = make_controller(name, PARAMS, 2e-6)
    path = tmp_path / "c.mcap"
    scen = Scenario("constant", "full", 0.3)
    with M.RunLogger(
        path, params=PARAMS, scenario=scen, controller=name, plant="lumped", argv=[]
    ) as logger:
        result = simulate(RunSpec.of(PARAMS, scen, name), on_rows=logger.on_rows, progress=False)
        logger.finish(result)
    assert logger.adaptive is ctrl.adaptive
    ts = M.read_timeseries(path)
    assert ts.columns == result.columns
    np.testing.assert_array_equal(ts.data, result.data)


def test_damaged_chunk_in_a_complete_file_is_a_clear_error(adaptive_run, tmp_path, capsys):
    from mcap.reader import make_reader

    path, _ = adaptive_run
    with open(path, "rb") as f:
        ci = make_reader(f).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    mid = ci.chunk_start_offset + ci.chunk_length // 2  # inside the compressed records
    data[mid] ^= 0xFF
    bad = tmp_path / "damaged.mcap"
    bad.write_bytes(bytes(data))
    assert cli.main(["export", str(bad), "--csv", str(tmp_path / "csv")]) == 2
    err = capsys.readouterr().err
    assert "damaged MCAP file" in err and "Traceback" not in err


def test_chunks_are_zstd_and_read_back(tmp_path):
    import zstandard
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    rows = np.zeros((250, len(LOG_COLUMNS)))
    rows[:, 0] = np.arange(250) * 1e-3
    rows[:, 1] = np.linspace(0, 300, 250)
    path = tmp_path / "z.mcap"
    with M.RunLogger(
        path, params=PARAMS, scenario=SHORT, controller="adaptive", plant="lumped", argv=[]
    ) as logger:
        logger.on_rows(rows)
    with open(path, "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert chunks and {c.compression for c in chunks} == {"zstd"}
    for c in chunks:
        assert len(zstandard.decompress(c.data, c.uncompressed_size)) == c.uncompressed_size
    np.testing.assert_array_equal(M.read_timeseries(path).column("force_N"), rows[:, 1])
