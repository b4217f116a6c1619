"""Tests that every command whose MuJoCo runs write an MCAP takes --viz-rate: simulate,
validate, safety and sweep refuse a bad one as simulate does (exit 2 naming it and its
range), hand a good one on, and the runs they save (RunStore, in this process or as a
RunJob on an executor, and a kept sweep point) carry the 3D scene at that rate."""

from __future__ import annotations

import json

import pytest

from bws_mj import cli, mcap as M
from bws_mj.params import ParamSet
from bws_mj.runner import Done, RunStore
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

SHORT = Scenario("constant", "full", 0.3)


def _transform_times(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [m.log_time for _, ch, m in make_reader(f).iter_messages(topics=[M.TOPIC_TRANSFORMS])]


COMMANDS = {
    "simulate": ["simulate", "--out", "{d}/o"],
    "validate": ["validate", "--out", "{d}/o"],
    "safety": ["safety", "--out", "{d}/o"],
    "sweep": ["sweep", "spec.toml", "--out", "{d}/o"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("bad", ["0", "-5", "nan", "inf", "fast"])
def test_a_bad_viz_rate_is_refused_with_exit_2_by_every_command(tmp_path, capsys, command, bad):
    argv = [a.format(d=tmp_path) for a in COMMANDS[command]] + ["--viz-rate", bad]
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--viz-rate" in err and ("> 0" in err or "a number" in err)
    assert "Traceback" not in err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("command,target", [
    ("validate", "analysis.validate.run_validation"),
    ("safety", "analysis.safety.run_study"),
    ("sweep", "bws_mj.sweep.execute.run_campaign"),
])
def test_each_command_hands_its_viz_rate_to_its_runs(tmp_path, monkeypatch, command, target):
    """The command passes --viz-rate on (a stand-in for the study records what it got)."""
    import importlib

    mod_name, fn = target.rsplit(".", 1)
    mod = importlib.import_module(mod_name)
    got = {}

    class Stop(Exception):
        pass

    def record(*a, **k):
        got.update(k)
        raise Stop

    monkeypatch.setattr(mod, fn, record)
    argv = [a.format(d=tmp_path) for a in COMMANDS[command]] + ["--viz-rate", "12.5"]
    if command == "sweep":  # no spec is read: the campaign stand-in stops first
        monkeypatch.setattr("bws_mj.sweep.spec.load_spec", lambda path: None)
    if command == "validate":
        argv.append("--serial")  # no Dask cluster for a stand-in
    with pytest.raises(Stop):
        cli.main(argv)
    assert got["viz_rate_hz"] == 12.5


class _Inline:
    """An executor that runs each task here, when it is submitted (RunJob's path)."""

    def submit(self, fn, *args, **kwargs):
        return Done(fn, *args, **kwargs)


@pytest.mark.parametrize("executor", [None, _Inline()], ids=["here", "as-a-job"])
def test_a_run_store_saves_its_runs_with_its_viz_rate(tmp_path, executor):
    store = RunStore(tmp_path, executor=executor, viz_rate_hz=20.0)
    store.submit(RunSpec.of(ParamSet(), SHORT, "model-based", plant="mujoco"), name="a").result()
    times = _transform_times(tmp_path / "001_a" / "run.mcap")
    assert len(times) == 6  # 0.3 s at 20 Hz: instants 0 ... 5
    default = RunStore(tmp_path / "d")
    default.run(RunSpec.of(ParamSet(), SHORT, "model-based", plant="mujoco"), name="a")
    assert len(_transform_times(tmp_path / "d" / "001_a" / "run.mcap")) == round(0.3 * M.VIZ_RATE_HZ)


def test_a_kept_sweep_point_carries_the_scene_at_the_viz_rate(tmp_path):
    from bws_mj.sweep.point import run_point

    point = {"index": 0, "key": "k", "seed": 0, "values": {}, "overrides": {},
             "options": {"plant": "mujoco", "duration": 0.3, "controller": "model-based"}}
    row = run_point(point, run_dir=str(tmp_path / "p"), keep="all", mcap=True, viz_rate_hz=10.0)
    assert row["ended"] == "completed", row["error"]
    assert len(_transform_times(tmp_path / "p" / "run.mcap")) == 3  # 0.3 s at 10 Hz
    opts = dict(point["options"], viz_rate=40.0)  # the point's own option, without --viz-rate
    run_point(dict(point, options=opts), run_dir=str(tmp_path / "q"), keep="all", mcap=True)
    assert len(_transform_times(tmp_path / "q" / "run.mcap")) == 12
    assert json.loads((tmp_path / "q" / "metrics.json").read_text())["ended"] == "completed"
