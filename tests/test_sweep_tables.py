"""A campaign's table says what it holds, and its report draws it whole.

results.parquet read with pandas (the project's environment has it) and with pyarrow: the
unit of every column and the campaign it belongs to; an axis with a unit is a column named
with it (``control_rate_hz``), not a bare ``control_rate`` beside the metric. The report's
plots: nothing cut off (every artist inside the figure), no warnings, every axis label with
its unit. The rows are written by hand (no runs): what is checked is the table and the plots.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from bws_mj.sweep.options import OPTIONS
from bws_mj.sweep.spec import OPTION_COLUMNS, campaign_from_dict
from bws_mj.sweep.table import Journal, open_campaign_dir, write_tables

SPEC = {
    "campaign": {"name": "cols", "seed": 3, "metric": "max_force_error_N"},
    "scenario": {"plant": "lumped", "compensation": "partial", "duration": 0.3},
    "axis": [
        {"name": "control_rate", "values": [2000.0]},
        {"name": ["controller", "params"],
         "values": [["model-based", "rate_1khz_paper_structure"],
                    ["force-integral", "rate_2khz_delay_robust"],
                    ["model-based", "rate_5khz"]]},
    ],
}


def _campaign_dir(tmp_path, spec=SPEC):
    campaign = campaign_from_dict(spec)
    out = tmp_path / "camp"
    open_campaign_dir(out, campaign)
    rng = np.random.default_rng(0)
    with Journal(out) as j:
        for p in campaign.points:
            stable = p.index != 2
            j.append({"point": p.index, "key": p.key, "seed": p.seed,
                      **{("control_rate_hz" if k == "control_rate" else k): v
                         for k, v in p.values.items()},
                      "stable": stable, "ended": "completed" if stable else "diverged",
                      "error": None if stable else "diverged", "point_wall_s": 0.2,
                      "worker": "here", "control_rate_hz": 2000.0,
                      "max_force_error_N": float(rng.uniform(1, 40)) if stable else None,
                      "rms_force_error_N": float(rng.uniform(1, 20)) if stable else None,
                      "evaluation_window_s_0": 0.1, "evaluation_window_s_1": 0.3})
    write_tables(out, campaign.axis_columns)
    return campaign, out


def test_pandas_reads_the_table_with_units_and_the_campaign(tmp_path):
    pd = pytest.importorskip("pandas")  # a dependency of the project: present
    import pyarrow.parquet as pq

    campaign, out = _campaign_dir(tmp_path)
    assert campaign.axis_columns == ["control_rate_hz", "controller", "params"]
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 3 and "control_rate" not in df.columns
    assert list(df["control_rate_hz"]) == [2000.0] * 3
    units = df.attrs["units"]
    assert set(units) == set(df.columns)
    assert units["control_rate_hz"] == "Hz" and units["max_force_error_N"] == "N"
    assert units["point_wall_s"] == "s" and units["evaluation_window_s_0"] == "s"
    assert units["controller"] == "" and units["stable"] == ""
    c = df.attrs["campaign"]
    assert (c["name"], c["identity"], c["points"]) == ("cols", campaign.identity, 3)
    assert c["spec"]["axis"][0]["name"] == "control_rate"
    # pyarrow alone: the same, in the schema's b"bws" key and on each field.
    schema = pq.read_schema(out / "results.parquet")
    meta = json.loads(schema.metadata[b"bws"])
    assert meta["units"] == units and meta["campaign"]["identity"] == campaign.identity
    assert schema.field("max_force_error_N").metadata[b"unit"] == b"N"


def test_every_option_with_a_unit_has_a_column_named_with_it():
    units = {"duration": "_s"}
    for name, opt in OPTIONS.items():
        if opt.kind == "rate":  # a number with a unit: seconds or Hz
            assert OPTION_COLUMNS.get(name) == name + units.get(name, "_hz"), name


def test_report_plots_are_whole_and_quiet(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from bws_mj.sweep.report import write_report

    _, out = _campaign_dir(tmp_path)
    seen = []
    save = Figure.savefig

    def checked(fig, *a, **kw):
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        box, whole = fig.get_tightbbox(r), fig.bbox_inches
        seen.append((box.x0 >= -0.01 and box.y0 >= -0.01 and box.x1 <= whole.x1 + 0.01
                     and box.y1 <= whole.y1 + 0.01, box, whole, fig))
        labels = [ax.get_xlabel() for ax in fig.axes] + [ax.get_ylabel() for ax in fig.axes]
        seen[-1] += (labels,)
        return save(fig, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", checked)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "Tight layout not applied", or any other
        written = write_report(out)
    assert any(p.name.startswith("heatmap_") for p in written)
    assert seen
    for inside, box, whole, _fig, labels in seen:
        assert inside, (box, whole)  # a one-column heat map: labels and colour bar all in
        assert "control_rate_hz [Hz]" in labels and "max_force_error_N [N]" in labels, labels


def test_the_shipped_rates_study_says_the_range_and_the_points_it_has():
    import re

    from bws_mj.sweep.spec import load_spec
    from tests.conftest import ROOT

    path = ROOT / "studies" / "rates.toml"
    head = path.read_text(encoding="utf-8").split("[campaign]")[0]
    campaign = load_spec(path)
    rates = [p.values["control_rate"] for p in campaign.points]
    lo, hi = re.search(r"from ([\d.]+) to ([\d.]+) kHz", head).groups()
    assert (float(lo), float(hi)) == (min(rates) / 1000, max(rates) / 1000)
    sets, n_rates, n = map(int, re.search(r"(\d+) gain sets x (\d+) rates = (\d+) points",
                                          head).groups())
    assert (n_rates, sets * n_rates, n) == (len(set(rates)), len(campaign.points),
                                            len(campaign.points))
