"""bws reproduce on shortened runs, against independent runs of the loop.

Oracles: every run's metrics in summary.json equal those of a separate
:func:`bws_mj.loop.simulate` run with the same settings, and its saved time series equal
that run's log; every number of summary.md's table is the summary.json value rounded to the
digits shown; each claim's verdict follows from the independent runs' numbers by the
criterion it states; each figure is a decodable PNG with data drawn on it.
"""

from __future__ import annotations

import json
import math
import re
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from bws_mj.loop import simulate
from bws_mj.params import ParamSet
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from tests.conftest import run_bws

#: Twelve runs of 3 M control periods each (the command's six and six independent ones).
pytestmark = pytest.mark.slow

#: Long enough to reach the constant reference's evaluation window (t >= 5 s).
DURATION_S = 6.0
#: Section 7: both controllers of the paper, three compensation variants (Table 2).
CONTROLLERS = ("model-based", "adaptive")
VARIANTS = ("full", "partial", "none")
#: summary.md table header -> metric of summary.json.
TABLE_COLUMNS = {
    "stable": "stable",
    r"max \|F error\| [N]": "max_force_error_N",
    "RMS F error [N]": "rms_force_error_N",
    "min F [N]": "min_rope_force_N",
    r"max \|M_Z\| run [N m]": "max_abs_torque_Nm",
    r"max \|M_Z\| window [N m]": "max_abs_torque_window_Nm",
    "wall [s]": "wall_time_s",
}
#: Metrics that depend on the machine, not on the run.
MACHINE_METRICS = {"wall_time_s", "run_id"}  # run_id: each saved run directory's own (manifest.json)


def _json_ready(obj: Any) -> Any:
    """Returns obj as JSON stores it: tuples as lists, non-finite floats as None."""
    if isinstance(obj, dict):
        return {str(k): _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory) -> tuple[Path, dict[str, Any]]:
    """Returns the output folder of `bws reproduce --duration 6` and its summary.json."""
    out = tmp_path_factory.mktemp("reproduce") / "rep"
    r = run_bws("reproduce", "--out", str(out), "--duration", f"{DURATION_S:g}", "--no-mcap")
    assert r.returncode == 0, r.stderr
    return out, json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def independent() -> dict[tuple[str, str], Any]:
    """Returns the six runs of Section 7 computed here, apart from the command."""
    params = ParamSet()
    return {
        (c, v): simulate(RunSpec.of(params, Scenario("constant", v, DURATION_S), c), progress=False)
        for c in CONTROLLERS for v in VARIANTS
    }


def _entry(summary: dict[str, Any], controller: str, variant: str) -> dict[str, Any]:
    (e,) = [e for e in summary["runs"]
            if (e["controller"], e["compensation"]) == (controller, variant)]
    return e


def test_every_run_equals_an_independent_run(reproduced, independent):
    out, summary = reproduced
    pairs = [(e["controller"], e["compensation"]) for e in summary["runs"]]
    assert sorted(pairs) == sorted(independent)
    for (c, v), run in independent.items():
        entry = _entry(summary, c, v)
        got = {k: x for k, x in entry["metrics"].items() if k not in MACHINE_METRICS}
        want = {k: x for k, x in _json_ready(run.metrics).items() if k not in MACHINE_METRICS}
        assert got == want, (c, v)
        assert got["stable"] is True and got["control_rate_hz"] == summary["control_rate_hz"]
        # The run's own files: metrics.json as in the summary, the log as computed here.
        saved = json.loads((out / entry["dir"] / "metrics.json").read_text())
        assert {k: saved[k] for k in entry["metrics"]} == entry["metrics"]
        with open(out / entry["dir"] / "timeseries.csv", encoding="utf-8") as fh:
            header = fh.readline().strip().split(",")
        assert tuple(header) == tuple(run.columns)
        data = np.loadtxt(out / entry["dir"] / "timeseries.csv", delimiter=",", skiprows=1)
        np.testing.assert_allclose(data, run.data, rtol=1e-9, atol=0)  # written with %.10g


def _cells(line: str) -> list[str]:
    return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]


def _shown(cell: str, value: Any) -> bool:
    """Returns True when the table cell is ``value`` rounded to the digits it shows."""
    if cell == "n/a":
        return value is None
    if cell in ("yes", "no"):
        return value is (cell == "yes")
    shown = Decimal(cell)
    half_ulp = 0.5 * 10.0 ** shown.as_tuple().exponent
    return isinstance(value, (int, float)) and abs(float(shown) - value) <= half_ulp * (1 + 1e-9)


def test_summary_table_shows_the_numbers_of_summary_json(reproduced):
    out, summary = reproduced
    md = (out / "summary.md").read_text()
    lines = md.splitlines()
    (h,) = [i for i, line in enumerate(lines) if line.startswith("| controller | variant |")]
    header = _cells(lines[h])
    assert set(TABLE_COLUMNS) <= set(header)
    rows = [_cells(line) for line in lines[h + 2:h + 2 + len(summary["runs"])]]
    seen = set()
    for row in rows:
        assert len(row) == len(header), row
        controller, variant = row[0], re.search(r"\((\w+)\)$", row[1]).group(1)
        metrics = _entry(summary, controller, variant)["metrics"]
        for col, cell in zip(header, row):
            if col in TABLE_COLUMNS:
                assert _shown(cell, metrics[TABLE_COLUMNS[col]]), (controller, variant, col, cell)
        seen.add((controller, variant))
    assert seen == {(c, v) for c in CONTROLLERS for v in VARIANTS}
    # The duration run, not the paper's 20 s; the control rate of the runs.
    assert f", {DURATION_S:g} s, control rate {summary['control_rate_hz']:g} Hz" in md


def _rms_difference_in_window(a: Any, b: Any) -> float:
    w0, w1 = a.metrics["evaluation_window_s"]
    n = min(len(a.data), len(b.data))
    t = a["t_s"][:n]
    m = (t >= w0) & (t <= w1)
    d = a["force_N"][:n][m] - b["force_N"][:n][m]
    return float(np.sqrt(np.mean(d**2)))


def test_each_claim_has_the_verdict_its_numbers_give(reproduced, independent):
    out, summary = reproduced
    md = (out / "summary.md").read_text()
    claims = summary["claims"]
    assert len(claims) == 4
    for c in claims:
        assert isinstance(c["holds"], bool), c
        assert f"### {'HOLDS' if c['holds'] else 'DOES NOT HOLD'}: {c['claim']}" in md
    taut, identical, adaptive_better, bounded = (
        next(c for c in claims if key in c["claim"].lower())
        for key in ("taut", "identical", "adaptive controller does better", "bounded"))

    # Claim 1: RMS difference of the force traces, full vs partial, within the stated limit.
    limit_n = float(re.search(r"\(([\d.]+) N\)", identical["criterion"]).group(1))
    holds = True
    for c in CONTROLLERS:
        rms = _rms_difference_in_window(independent[(c, "full")], independent[(c, "partial")])
        assert identical["numbers"][c]["rms_force_difference_N"] == rms
        holds &= rms <= limit_n
    assert identical["holds"] is holds

    # Claim 2: the rope stays taut in every run.
    mins = [r.metrics["min_rope_force_N"] for r in independent.values()]
    assert taut["holds"] is all(m > 0 for m in mins)

    # Claim 3: adaptive beats model-based without compensation (RMS and maximum).
    mb, ad = independent[("model-based", "none")].metrics, independent[("adaptive", "none")].metrics
    assert adaptive_better["holds"] is (
        ad["rms_force_error_N"] < mb["rms_force_error_N"]
        and ad["max_force_error_N"] < mb["max_force_error_N"])

    # Claim 4: reported on the adaptive runs' own estimates.
    for v in VARIANTS:
        run = independent[("adaptive", v)]
        assert bounded["numbers"][v]["a_hat_4_final"] == float(run["a_hat_4"][-1])
        assert np.all(np.isfinite(np.stack([run[f"a_hat_{i}"] for i in range(1, 9)])))


def test_every_figure_is_a_png_with_data_drawn(reproduced):
    out, summary = reproduced
    md = (out / "summary.md").read_text()
    numbers = sorted(int(re.match(r"fig(\d\d)_", n).group(1)) for n in summary["figures"])
    assert numbers == list(range(5, 11))  # equivalents of the paper's Figs. 5-10
    for name in summary["figures"]:
        path = out / name
        with Image.open(path) as im:
            assert im.format == "PNG"
            im.verify()
        with Image.open(path) as im:
            rgb = np.asarray(im.convert("RGB"), dtype=np.int32)
        assert rgb.shape[0] > 100 and rgb.shape[1] > 100, name
        colours = np.unique((rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2])
        assert colours.size > 16, name  # not a blank canvas
        # Axes, ticks and text are grey; only data lines are coloured.
        coloured = (rgb.max(axis=2) - rgb.min(axis=2)) > 60
        assert coloured.mean() > 1e-3, name
        assert f"]({name})" in md


def test_a_duration_that_ends_before_the_window_is_refused(tmp_path):
    out = tmp_path / "short"
    proc = run_bws("reproduce", "--duration", "3", "--out", str(out))
    assert proc.returncode == 2
    assert "--duration 3 s ends before the evaluation window starts" in proc.stderr
    assert "valid: a duration > 5 s" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()  # refused before anything is written
