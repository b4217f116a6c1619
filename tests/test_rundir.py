"""Run directories written whole (issue 14): a temporary directory beside --out renamed into
place, manifest.json with sizes and hashes, --overwrite, a lock against a second writer, disk
full as exit 4, and --deterministic reruns that give the same bytes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bws_mj import cli
from bws_mj.mcap import read_info
from bws_mj.params import load_params
from bws_mj.rundir import verify_manifest
from bws_mj.runner import run_and_save
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from tests.conftest import run_bws

ROOT = Path(__file__).resolve().parents[1]
SHORT = ("simulate", "--params", "rate_2khz", "--duration", "0.2")


def _leftovers(out: Path) -> list[str]:
    """Returns what a run left beside ``out`` (OUT.partial-PID, OUT.lock, OUT.old-PID)."""
    return sorted(p.name for p in out.parent.glob(f"{out.name}.*"))


def _main(capsys, *argv: str) -> tuple[int, str]:
    code = cli.main(list(argv))
    return code, capsys.readouterr().err


def test_a_run_directory_holds_its_files_and_a_manifest_of_them(tmp_path, capsys):
    out = tmp_path / "run"
    code, err = _main(capsys, *SHORT, "--out", str(out))
    assert code == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert names == ["manifest.json", "metrics.json", "run.mcap", "timeseries.csv"]
    assert verify_manifest(out) == []
    man = json.loads((out / "manifest.json").read_text())
    assert [f["name"] for f in man["files"]] == names[1:]
    m = json.loads((out / "metrics.json").read_text())
    info = read_info(out / "run.mcap")
    # Every file belongs to this run: the same id in all three.
    assert man["run_id"] == m["run_id"] == info.metadata["bws.run"]["run_id"]
    assert len(man["run_id"]) == 32 and man["ended"] == m["ended"] == "completed"
    assert _leftovers(out) == []
    # A file changed after the run no longer matches its manifest.
    with open(out / "timeseries.csv", "a") as fh:
        fh.write("1,2,3\n")
    assert verify_manifest(out) == ["timeseries.csv: size or sha256 differs from the manifest"]


def test_an_out_holding_a_run_is_refused_and_overwrite_replaces_it_whole(tmp_path, capsys):
    out = tmp_path / "run"
    assert _main(capsys, *SHORT, "--out", str(out))[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    code, err = _main(capsys, *SHORT, "--no-mcap", "--out", str(out))
    assert code == 2 and "is not empty" in err and "--overwrite" in err and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # untouched
    code, err = _main(capsys, *SHORT, "--no-mcap", "--overwrite", "--out", str(out))
    assert code == 0, err
    # The old run.mcap does not survive beside a --no-mcap run.
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "metrics.json", "timeseries.csv"]
    assert verify_manifest(out) == [] and _leftovers(out) == []


def test_overwrite_never_removes_a_directory_that_holds_no_bws_output(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    code, err = _main(capsys, *SHORT, "--overwrite", "--out", str(out))
    assert code == 2 and "does not hold a bws run" in err
    assert (out / "thesis.tex").read_text() == "years of work"


def test_an_empty_out_is_used(tmp_path, capsys):
    out = tmp_path / "empty"
    out.mkdir()
    assert _main(capsys, *SHORT, "--no-mcap", "--out", str(out))[0] == 0
    assert verify_manifest(out) == []


def test_a_run_refused_before_its_first_row_leaves_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    code, err = _main(capsys, "simulate", "--duration", "1e6", "--out", str(out))
    assert code == 2 and "max_output_bytes" in err
    assert not out.exists() and _leftovers(out) == []


@pytest.mark.parametrize("old", [False, True])
def test_a_run_that_fails_is_moved_into_place_saying_error(tmp_path, old):
    out = tmp_path / "run"
    if old:  # an older, "completed" run there: none of its files may stay
        out.mkdir()
        (out / "metrics.json").write_text('{"ended": "completed", "stable": true}')
        (out / "timeseries.csv").write_text("t_s\n0\n")

    def boom(result, logger):
        raise RuntimeError("the renderer's worker died")

    with pytest.raises(RuntimeError, match="worker died"):
        run_and_save(
            RunSpec.of(load_params("rate_2khz"), Scenario("constant", "full", 0.2), "model-based"),
            out=out, after_run=boom, overwrite=old,
        )
    m = json.loads((out / "metrics.json").read_text())
    assert m["ended"] == "error" and m["stable"] is None
    assert m["message"] == "RuntimeError: the renderer's worker died"
    assert m["files_missing"] == ["timeseries.csv"]
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "metrics.json", "run.mcap"]
    assert verify_manifest(out) == [] and _leftovers(out) == []
    info = read_info(out / "run.mcap")
    assert info.complete and info.ended == "error"


def _bws_limited(max_bytes: int, *argv: str) -> subprocess.CompletedProcess:
    """Runs ``bws ARGV`` with every file it writes limited to ``max_bytes`` (RLIMIT_FSIZE) and
    SIGXFSZ ignored, so that a write past the limit fails with EFBIG as on a full disk."""
    wrapper = (
        "import os, resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({max_bytes}, {max_bytes}))\n"
        "os.execv(sys.executable, [sys.executable, '-m', 'bws_mj.cli', *sys.argv[1:]])\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONDONTWRITEBYTECODE": "1",
           "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-c", wrapper, *argv], capture_output=True, text=True,
                          timeout=300, env=env, cwd=ROOT)


@pytest.mark.parametrize("mcap", [False, True], ids=["no-mcap", "mcap"])
def test_a_full_disk_is_exit_4_and_never_completed(tmp_path, mcap):
    out = tmp_path / "run"
    argv = ["simulate", "--params", "rate_2khz", "--duration", "5", "--out", str(out)]
    proc = _bws_limited(300_000, *argv, *([] if mcap else ["--no-mcap"]))
    assert proc.returncode == 4, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    assert "no room on the disk" in proc.stderr and "ended: disk-full" in proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["ended"] == "disk-full" and m["stable"] is None and "no room" in m["message"]
    names = sorted(p.name for p in out.iterdir())
    assert "timeseries.csv" not in names  # never a cut CSV beside the metrics
    assert names == (["manifest.json", "metrics.json"] + (["run.mcap"] if mcap else []))
    assert verify_manifest(out) == [] and _leftovers(out) == []
    # The same run with room completes: the limit, not the run, made it fail.
    ok = _bws_limited(50_000_000, *argv, "--no-mcap", "--out", str(tmp_path / "roomy"))
    assert ok.returncode == 0, ok.stderr
    assert json.loads((tmp_path / "roomy" / "metrics.json").read_text())["ended"] == "completed"


def test_a_second_writer_of_the_same_out_is_refused(tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
    first = subprocess.Popen(
        [sys.executable, "-m", "bws_mj.cli", "simulate", "--params", "rate_2khz", "--plant",
         "mujoco", "--duration", "60", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        partial = out.with_name(f"{out.name}.partial-{first.pid}")
        deadline = time.monotonic() + 120
        while not (partial / "run.mcap").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert first.poll() is None, first.communicate()
        second = run_bws("simulate", "--params", "rate_2khz", "--duration", "0.2", "--overwrite",
                         "--out", str(out))
        assert second.returncode == 2, second.stderr
        assert f"another process (pid {first.pid}) is writing --out" in second.stderr
        assert "Traceback" not in second.stderr
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=60)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 130, err
    # The first run's directory is whole and its own: the second wrote nothing.
    assert verify_manifest(out) == [] and _leftovers(out) == []
    assert json.loads((out / "metrics.json").read_text())["ended"] == "interrupted"


def _files(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())}


@pytest.mark.parametrize("epoch", [None, "1700000000"])
def test_deterministic_reruns_give_the_same_bytes(tmp_path, epoch):
    env = {k: v for k, v in os.environ.items() if k != "SOURCE_DATE_EPOCH"}
    if epoch is not None:
        env["SOURCE_DATE_EPOCH"] = epoch
    argv = ["simulate", "--plant", "mujoco", "--params", "rate_2khz", "--force-noise", "--seed",
            "3", "--duration", "0.2"]
    runs = []
    for name, extra in (("a", ["--deterministic"]), ("b", ["--deterministic", "--overwrite"]),
                        ("b", ["--deterministic", "--overwrite"])):
        proc = run_bws(*argv, *extra, "--out", str(tmp_path / name), env=env)
        assert proc.returncode == 0, proc.stderr
        runs.append(_files(tmp_path / name))
    a, b1, b2 = runs
    assert sorted(b1) == ["manifest.json", "metrics.json", "run.mcap", "timeseries.csv"]
    assert b1 == b2  # the same command and seed: the same bytes, manifest included
    man = json.loads(b1["manifest.json"])
    when = "1970-01-01T00:00:00+00:00" if epoch is None else "2023-11-14T22:13:20+00:00"
    assert man["created_utc"] == when
    assert read_info(tmp_path / "b" / "run.mcap").metadata["bws.run"]["created_utc"] == when
    assert "wall_time_s" not in json.loads(b1["metrics.json"])
    # The data is the same in another --out; the command line (recorded) differs.
    assert a["timeseries.csv"] == b1["timeseries.csv"]
    assert a["manifest.json"] != b1["manifest.json"]


def test_without_deterministic_runs_differ_and_the_flag_holds_for_one_command(tmp_path, capsys):
    from bws_mj.mcap.provenance import source_date_epoch

    if os.environ.get("SOURCE_DATE_EPOCH"):
        pytest.skip("SOURCE_DATE_EPOCH is set in this environment")
    outs = [tmp_path / "x", tmp_path / "y"]
    assert _main(capsys, *SHORT, "--no-mcap", "--deterministic", "--out", str(outs[0]))[0] == 0
    assert source_date_epoch() is None  # cli.main undid it
    assert _main(capsys, *SHORT, "--no-mcap", "--out", str(outs[1]))[0] == 0
    mx, my = (json.loads((o / "metrics.json").read_text()) for o in outs)
    assert "wall_time_s" not in mx and "wall_time_s" in my
    assert mx["run_id"] != my["run_id"]


@pytest.mark.parametrize("command", [
    ["reproduce", "--duration", "6"],
    ["safety"],
    ["validate", "--quick"],
])
def test_a_study_into_a_directory_holding_an_older_one_is_refused(tmp_path, capsys, command):
    out = tmp_path / "study"
    (out / "model-based_full").mkdir(parents=True)
    (out / "model-based_full" / "metrics.json").write_text('{"ended": "completed"}')
    (out / "summary.json").write_text("{}")
    code, err = _main(capsys, *command, "--out", str(out))
    assert code == 2 and "is not empty" in err and "--overwrite" in err and "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == ["model-based_full", "summary.json"]


def test_render_refuses_an_existing_video(tmp_path, capsys):
    mp4 = tmp_path / "v.mp4"
    mp4.write_bytes(b"an older render")
    code, err = _main(capsys, "render", "--duration", "0.1", "--out", str(mp4))
    assert code == 2 and "exists (an older render)" in err and "--overwrite" in err
    assert mp4.read_bytes() == b"an older render" and not (tmp_path / "v.d").exists()
