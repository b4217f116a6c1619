"""bws study controllers: the quick grid end to end (designs, MuJoCo runs, table, figure),
the Dask executor against the serial runs, the conclusion's counting, bad input."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace

from analysis import controllers_study as cs
from tests.cli_inprocess import bws


def test_quick_study_writes_the_table_the_runs_and_a_figure(tmp_path, capsys):
    out = tmp_path / "s"
    code, _text, err = bws(capsys, "study", "controllers", "--quick", "--serial", "--out", str(out))
    assert code == 0, err
    assert "Traceback" not in err and "runs" in err  # progress lines on stderr, off a terminal
    data = json.loads((out / "controllers.json").read_text())
    g = cs.QUICK
    assert len(data["runs"]) == g.runs == 4 and len(data["rows"]) == 1
    row = data["rows"][0]
    assert row["controller"] == "cascade" and row["margins_met"]
    for r in data["runs"]:
        assert r["stable"] and r["error"] is None, r
        # the cascade on the MuJoCo plant with every effect: the 6 N target
        assert 0.0 < r["max_force_error_n"] <= 6.0, r
    by = {(r["rope"], r["torso_noise_m"]): r["max_force_error_n"] for r in data["runs"]}
    assert by[("tendon", 1e-4)] != by[("tendon", 0.0)]  # the torso noise reaches the loop
    assert by[("sectioned", 0.0)] != by[("tendon", 0.0)]  # two rope models, two plants
    with open(out / "controllers.csv", encoding="utf-8") as fh:
        assert len(list(csv.DictReader(fh))) == 4
    md = (out / "controllers.md").read_text()
    assert "| cascade | 1000 | 1 | yes |" in md and "controllers.png" in md
    assert (out / "controllers.png").stat().st_size > 1000


def test_the_study_on_dask_equals_the_serial_study(tmp_path):
    from bws_mj.sweep.tasks import TaskExecutor

    grid = replace(cs.QUICK, ropes=("tendon",), torso_noises_m=(1e-4,), duration_s=5.5)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    serial = cs.run_study(tmp_path / "a", grid=grid)
    with TaskExecutor(workers=1, progress=False, label="controllers") as ex:
        dask = cs.run_study(tmp_path / "b", grid=grid, executor=ex)
    key = ("controller", "rate_hz", "delay_periods", "torso_noise_m", "rope", "rope_scale",
           "max_force_error_n", "rms_force_error_n")
    assert [[r[k] for k in key] for r in dask["runs"]] == [
        [r[k] for k in key] for r in serial["runs"]]


def _run(c, e, scale=1.0):
    return {"controller": c, "rate_hz": 1000.0, "delay_periods": 1, "torso_noise_m": 0.0,
            "rope": "tendon", "rope_scale": scale, "max_force_error_n": e}


def test_the_conclusion_counts_point_by_point():
    runs = [_run("adaptive-force-integral", 2.0, 0.5), _run("force-integral", 4.0, 0.5),
            _run("lqg", 3.0, 0.5), _run("cascade", 1.0, 0.5),  # better than FI, worse than best
            _run("adaptive-force-integral", 2.0, 1.0), _run("force-integral", 2.05, 1.0),
            _run("lqg", 5.0, 1.0), _run("cascade", 6.0, 1.0),  # same as FI, better than best
            _run("adaptive-force-integral", math.inf, 2.0), _run("force-integral", 3.0, 2.0),
            _run("lqg", 3.0, 2.0)]  # diverged: worse than both
    f = cs.adaptation_findings(runs)
    a, g = f["vs_force_integral"], f["vs_good_structure"]
    assert (a["better"], a["same"], a["worse"]) == (1, 1, 1)
    assert (g["better"], g["same"], g["worse"]) == (1, 0, 2)
    assert [p["rope_scale"] for p in g["points"]] == [1.0] and g["points"][0]["other_n"] == 5.0


def test_a_too_short_duration_exits_2_naming_it(tmp_path, capsys):
    out = tmp_path / "s"
    code, _, err = bws(capsys, "study", "controllers", "--quick", "--serial", "--duration", "3",
                       "--out", str(out))
    assert code == 2 and "--duration" in err and "Traceback" not in err


def test_an_unknown_controller_exits_2_naming_it(tmp_path, capsys):
    code, _, err = bws(capsys, "study", "controllers", "--controllers", "lqg,pid", "--serial",
                       "--out", str(tmp_path / "s"))
    assert code == 2 and "--controllers" in err and "pid" in err and "cascade" in err


def test_the_adaptive_law_adapts_with_the_shipped_set_nearest_in_rate():
    from bws_mj.params import load_params

    for rate in (500.0, 1000.0, 2000.0, 5000.0):
        name = cs.adaptation_source(rate)
        d = load_params(name).design
        assert d.controllers[0].startswith("adaptive")
        assert abs(math.log(d.control_rate_hz / rate)) <= math.log(2.0) + 1e-12, (rate, name)
