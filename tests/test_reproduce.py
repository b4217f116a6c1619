"""bws reproduce: files, figures and claims, on shortened runs."""

from __future__ import annotations

import json

from tests.conftest import run_bws


def test_reproduce_writes_summary_and_figures(tmp_path):
    out = tmp_path / "rep"
    r = run_bws("reproduce", "--out", str(out), "--duration", "6", "--no-mcap")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert len(s["runs"]) == 6
    assert {(e["controller"], e["compensation"]) for e in s["runs"]} == {
        (c, v) for c in ("model-based", "adaptive") for v in ("full", "partial", "none")}
    assert len(s["claims"]) == 4 and all(isinstance(c["holds"], bool) for c in s["claims"])
    for name in s["figures"]:
        p = out / name
        assert p.stat().st_size > 10_000  # a real plot, not an empty canvas
    md = (out / "summary.md").read_text()
    assert "| model-based | variant 1 (full) |" in md
    assert md.count("### HOLDS: ") + md.count("### DOES NOT HOLD: ") == 4
    # Claim 1 uses the runs' own numbers: variants 1 and 2 of the model-based run.
    c1 = s["claims"][0]["numbers"]["model-based"]
    full = next(e for e in s["runs"] if e["dir"] == "model-based_full")["metrics"]
    assert c1["max_force_error_full_N"] == full["max_force_error_N"]
