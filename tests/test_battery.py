"""The bad-input battery (issue 14): every command fed what a hostile user would feed it.

Each case asserts the exit code, that there is no traceback, that the message names what
is wrong (the option or field), and that nothing new in the case's folder claims a result:
a refused command writes no file at all. Commands run in this process (``bws_mj.cli.main``)
so that the whole battery takes seconds.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bws_mj import cli
from bws_mj.runspec import RunSpec

GOOD_TOML = "[device]\nrope_stiffness_n_per_m = 1.0e6\n"
SPEC_OK = '[scenario]\nduration = 0.1\n[[axis]]\nname = "controller"\nvalues = ["model-based"]\n'

# (id, argv with {d} for the case's folder, files to make first {name: text|None=dir},
#  exit code, needles the message must hold)
CASES: list[tuple[str, list[str], dict[str, str | None], int, tuple[str, ...]]] = [
    # -- simulate: options --------------------------------------------------------------
    ("sim-duration-zero", ["simulate", "--duration", "0", "--out", "{d}/o"], {}, 2, ("--duration", "> 0")),
    ("sim-duration-negative", ["simulate", "--duration", "-1", "--out", "{d}/o"], {}, 2, ("--duration", "> 0")),
    ("sim-duration-nan", ["simulate", "--duration", "nan", "--out", "{d}/o"], {}, 2, ("--duration", "finite")),
    ("sim-duration-inf", ["simulate", "--duration", "inf", "--out", "{d}/o"], {}, 2, ("--duration", "finite")),
    ("sim-duration-text", ["simulate", "--duration", "ten", "--out", "{d}/o"], {}, 2, ("--duration", "expected a number")),
    ("sim-duration-huge", ["simulate", "--duration", "1e30", "--out", "{d}/o"], {}, 2, ("max_output_bytes", "--duration at most")),
    ("sim-runs-for-years", ["simulate", "--duration", "1e9", "--log-rate", "0.001", "--out", "{d}/o"], {}, 2,
     ("--duration 1e+09 s", "years of wall time", "max_wall_s", "--duration at most")),
    ("sim-output-limit-small", ["simulate", "--params", "{d}/p.toml", "--duration", "30", "--out", "{d}/o"],
     {"p.toml": "[limits]\nmax_output_bytes = 1e5\n"}, 2, ("max_output_bytes = 100 kB", "--duration at most")),
    ("sim-output-limit-bad", ["simulate", "--params", "{d}/p.toml", "--out", "{d}/o"],
     {"p.toml": "[limits]\nmax_output_bytes = -5\n"}, 2, ("limits.max_output_bytes",)),
    ("sim-control-rate-zero", ["simulate", "--control-rate", "0", "--out", "{d}/o"], {}, 2, ("--control-rate", "> 0")),
    ("sim-control-rate-unstable", ["simulate", "--control-rate", "10", "--out", "{d}/o"], {}, 2,
     ("--control-rate 10 Hz is unstable", "--force")),
    ("sim-log-rate-zero", ["simulate", "--log-rate", "0", "--out", "{d}/o"], {}, 2, ("--log-rate", "> 0")),
    ("sim-log-rate-negative", ["simulate", "--log-rate", "-5", "--out", "{d}/o"], {}, 2, ("--log-rate", "> 0")),
    ("sim-viz-rate-zero", ["simulate", "--viz-rate", "0", "--out", "{d}/o"], {}, 2, ("--viz-rate", "> 0")),
    ("sim-seed-negative", ["simulate", "--seed", "-1", "--out", "{d}/o"], {}, 2, ("--seed", ">= 0")),
    ("sim-seed-fraction", ["simulate", "--seed", "1.5", "--out", "{d}/o"], {}, 2, ("--seed", "expected an integer")),
    ("sim-plant-unknown", ["simulate", "--plant", "rigid", "--out", "{d}/o"], {}, 2, ("--plant", "invalid choice", "lumped")),
    ("sim-controller-unknown", ["simulate", "--controller", "pid", "--out", "{d}/o"], {}, 2,
     ("--controller", "invalid choice", "model-based")),
    ("sim-compensation-unknown", ["simulate", "--compensation", "most", "--out", "{d}/o"], {}, 2,
     ("--compensation", "invalid choice", "partial")),
    ("sim-reference-unknown", ["simulate", "--reference", "step", "--out", "{d}/o"], {}, 2,
     ("--reference", "invalid choice", "sigmoid")),
    ("sim-adaptation-unknown", ["simulate", "--adaptation", "magic", "--out", "{d}/o"], {}, 2, ("--adaptation", "invalid choice")),
    ("sim-friction-lumped", ["simulate", "--friction", "--out", "{d}/o"], {}, 2, ("--friction", "--plant mujoco")),
    ("sim-substeps-lumped", ["simulate", "--substeps", "3", "--out", "{d}/o"], {}, 2, ("--substeps", "--plant mujoco")),
    ("sim-design-controller", ["simulate", "--params", "rate_1khz", "--controller", "adaptive", "--out", "{d}/o"], {}, 2,
     ("rate_1khz", "was designed for --controller", "--force")),
    ("sim-unknown-option", ["simulate", "--durration", "1", "--out", "{d}/o"], {}, 2, ("unrecognized arguments", "--durration")),
    # -- simulate: --out -----------------------------------------------------------------
    ("sim-out-missing", ["simulate", "--duration", "0.1"], {}, 2, ("--out", "required")),
    ("sim-out-empty", ["simulate", "--out", ""], {}, 2, ("--out", "empty")),
    ("sim-out-is-file", ["simulate", "--duration", "0.1", "--out", "{d}/f"], {"f": "x"}, 2,
     ("--out", "exists and is not a directory")),
    ("sim-out-holds-run", ["simulate", "--duration", "0.1", "--out", "{d}/old"],
     {"old": None, "old/metrics.json": '{"ended": "completed", "stable": true}'}, 2,
     ("--out", "is not empty", "--overwrite")),
    ("sim-overwrite-foreign", ["simulate", "--duration", "0.1", "--overwrite", "--out", "{d}/mine"],
     {"mine": None, "mine/notes.txt": "mine"}, 2, ("--overwrite", "does not hold a bws run")),
    # -- simulate: --params --------------------------------------------------------------
    ("params-missing-file", ["simulate", "--params", "{d}/nope.toml", "--out", "{d}/o"], {}, 2,
     ("nope.toml", "does not exist")),
    ("params-a-directory", ["simulate", "--params", "{d}/pdir", "--out", "{d}/o"], {"pdir": None}, 2,
     ("is a directory", "expected a TOML file")),
    ("params-dev-null", ["simulate", "--params", "/dev/null", "--out", "{d}/o"], {}, 2,
     ("not a regular file", "expected a TOML file")),
    ("params-bad-toml", ["simulate", "--params", "{d}/p.toml", "--out", "{d}/o"], {"p.toml": "[device\nx=1"}, 2,
     ("p.toml", "TOML")),
    ("params-unknown-section", ["simulate", "--params", "{d}/p.toml", "--out", "{d}/o"],
     {"p.toml": "[gearbox]\nratio = 3\n"}, 2, ("gearbox",)),
    ("params-unknown-field", ["simulate", "--params", "{d}/p.toml", "--out", "{d}/o"],
     {"p.toml": "[device]\nrope_stifness = 3\n"}, 2, ("rope_stifness",)),
    ("params-wrong-type", ["simulate", "--params", "{d}/p.toml", "--out", "{d}/o"],
     {"p.toml": '[device]\nrope_stiffness_n_per_m = "stiff"\n'}, 2, ("rope_stiffness_n_per_m",)),
    ("params-negative", ["simulate", "--params", "{d}/p.toml", "--out", "{d}/o"],
     {"p.toml": "[device]\nrope_stiffness_n_per_m = -1.0\n"}, 2, ("rope_stiffness_n_per_m",)),
    ("params-torso-10m", ["simulate", "--params", "{d}/p.toml", "--out", "{d}/o"],
     {"p.toml": "[torso]\namplitude_m = 10.0\n"}, 2, ("torso.amplitude_m", "torso.max_amplitude_m")),
    ("params-unknown-gainset", ["simulate", "--params", "rate_3khz", "--out", "{d}/o"], {}, 2,
     ("rate_3khz", "rate_2khz")),
    # -- render --------------------------------------------------------------------------
    ("render-not-mp4", ["render", "--duration", "0.1", "--out", "{d}/v.avi"], {}, 2, ("--out", ".mp4")),
    ("render-out-a-dir", ["render", "--duration", "0.1", "--out", "{d}/v.mp4"], {"v.mp4": None}, 2,
     ("--out", "is a directory")),
    ("render-out-exists", ["render", "--duration", "0.1", "--out", "{d}/v.mp4"], {"v.mp4": "old"}, 2,
     ("--out", "exists", "--overwrite")),
    ("render-sidecar-holds-run", ["render", "--duration", "0.1", "--out", "{d}/v.mp4"],
     {"v.d": None, "v.d/metrics.json": "{}"}, 2, ("side folder of --out", "is not empty")),
    ("render-width-text", ["render", "--width", "wide", "--out", "{d}/v.mp4"], {}, 2,
     ("--width", "expected an integer number of pixels")),
    ("render-fps-zero", ["render", "--fps", "0", "--out", "{d}/v.mp4"], {}, 2, ("--fps", "> 0")),
    ("render-speed-negative", ["render", "--speed", "-2", "--out", "{d}/v.mp4"], {}, 2, ("--speed", "> 0")),
    ("render-backend-unknown", ["render", "--backend", "vulkan", "--out", "{d}/v.mp4"], {}, 2,
     ("--backend", "invalid choice", "egl")),
    ("render-friction-lumped", ["render", "--plant", "lumped", "--friction", "--out", "{d}/v.mp4"], {}, 2,
     ("--friction", "--plant mujoco")),
    # -- export and inspect --------------------------------------------------------------
    ("export-missing-file", ["export", "{d}/none.mcap", "--csv", "{d}/csv"], {}, 2, ("none.mcap",)),
    ("export-not-mcap", ["export", "{d}/t.mcap", "--csv", "{d}/csv"], {"t.mcap": "hello"}, 2, ("MCAP",)),
    ("export-csv-missing", ["export", "{d}/t.mcap"], {}, 2, ("--csv", "required")),
    ("export-csv-a-file", ["export", "{run}", "--csv", "{d}/f"], {"f": "x"}, 2, ("--csv", "is not a directory")),
    ("export-csv-not-empty", ["export", "{run}", "--csv", "{d}/full"],
     {"full": None, "full/metrics.json": "{}"}, 2, ("is not empty",)),
    ("export-truncated", ["export", "{cut}", "--csv", "{d}/csv"], {}, 2, ("truncated", "--recover")),
    ("inspect-missing-file", ["inspect", "{d}/none.mcap"], {}, 2, ("none.mcap",)),
    ("inspect-text-file", ["inspect", "{d}/t.mcap"], {"t.mcap": "hello world"}, 2, ("MCAP",)),
    ("inspect-empty-file", ["inspect", "{d}/e.mcap"], {"e.mcap": ""}, 2, ("MCAP",)),
    ("inspect-a-directory", ["inspect", "{d}/dir.mcap"], {"dir.mcap": None}, 2, ("dir.mcap",)),
    ("inspect-truncated", ["inspect", "{cut}"], {}, 2, ("truncated", "--recover")),
    ("inspect-damaged-chunk", ["inspect", "{damaged}"], {}, 2, ("damaged MCAP file",)),
    # -- stability -----------------------------------------------------------------------
    ("stab-out-missing", ["stability"], {}, 2, ("--out", "required")),
    ("stab-controller-unknown", ["stability", "--controller", "pid", "--out", "{d}/s"], {}, 2,
     ("--controller", "invalid choice")),
    ("stab-gainset-unknown", ["stability", "--gainset", "rate_3khz", "--out", "{d}/s"], {}, 2, ("rate_3khz",)),
    ("stab-control-rate-zero", ["stability", "--control-rate", "0", "--out", "{d}/s"], {}, 2,
     ("--control-rate", "> 0")),
    ("stab-lyapunov-negative", ["stability", "--lyapunov-duration", "-1", "--out", "{d}/s"], {}, 2,
     ("--lyapunov-duration", ">= 0")),
    ("stab-out-holds-report", ["stability", "--lyapunov-duration", "0", "--no-plots", "--out", "{d}/s"],
     {"s": None, "s/stability.json": "{}"}, 2, ("--out", "is not empty", "--overwrite")),
    ("stab-overwrite-foreign", ["stability", "--overwrite", "--out", "{d}/s"],
     {"s": None, "s/notes.txt": "mine"}, 2, ("--overwrite", "does not hold a bws output")),
    ("stab-params-missing", ["stability", "--params", "{d}/nope.toml", "--out", "{d}/s"], {}, 2,
     ("nope.toml", "does not exist")),
    # -- params --------------------------------------------------------------------------
    ("params-cmd-missing", ["params", "--params", "{d}/nope.toml"], {}, 2, ("nope.toml", "does not exist")),
    ("params-cmd-unknown-field", ["params", "--params", "{d}/p.toml"], {"p.toml": "[device]\nwheel = 1\n"}, 2,
     ("wheel",)),
    ("params-cmd-bad-toml", ["params", "--params", "{d}/p.toml"], {"p.toml": "= = ="}, 2, ("TOML",)),
    # -- sweep ---------------------------------------------------------------------------
    ("sweep-spec-missing", ["sweep", "{d}/none.toml", "--out", "{d}/c", "--serial"], {}, 2, ("none.toml",)),
    ("sweep-out-missing", ["sweep", "{d}/s.toml", "--serial"], {"s.toml": SPEC_OK}, 2, ("--out",)),
    ("sweep-unknown-option", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--serial"],
     {"s.toml": "[scenario]\nduraton = 1.0\n[[axis]]\nname = \"seed\"\nvalues = [1]\n"}, 2, ("duraton",)),
    ("sweep-unknown-field", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--serial"],
     {"s.toml": '[scenario]\nduration = 0.1\n[[axis]]\nname = "device.wheel"\nvalues = [1.0]\n'}, 2,
     ("device.wheel",)),
    ("sweep-bad-controller", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--serial"],
     {"s.toml": '[scenario]\nduration = 0.1\n[[axis]]\nname = "controller"\nvalues = ["pid"]\n'}, 2,
     ("pid",)),
    ("sweep-inverted-range", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--serial"],
     {"s.toml": '[campaign]\ndraws = 2\n[scenario]\nduration = 0.1\n[[axis]]\n'
                'name = "device.rope_stiffness_n_per_m"\nuniform = { low = 2e6, high = 1e6 }\n'}, 2,
     ("device.rope_stiffness_n_per_m",)),
    ("sweep-bad-toml", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--serial"], {"s.toml": "[[axis"}, 2,
     ("s.toml",)),
    ("sweep-keep-unknown", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--keep", "some"], {"s.toml": SPEC_OK}, 2,
     ("--keep", "invalid choice")),
    # -- study, layout and the studies ---------------------------------------------------
    ("study-unknown", ["study", "gains", "--out", "{d}/s"], {}, 2, ("invalid choice", "adaptation")),
    ("study-out-missing", ["study", "adaptation"], {}, 2, ("--out", "required")),
    ("study-long-short", ["study", "adaptation", "--long", "--long-duration", "10", "--out", "{d}/s"], {}, 2,
     ("--long-duration", ">= 125")),
    ("layout-out-missing", ["layout"], {}, 2, ("--out", "required")),
    ("layout-out-empty", ["layout", "--out", ""], {}, 2, ("--out", "empty")),
    ("layout-out-a-dir", ["layout", "--out", "{d}/ldir"], {"ldir": None}, 2, ("--out",)),
    ("reproduce-too-short", ["reproduce", "--duration", "2", "--out", "{d}/r"], {}, 2,
     ("--duration 2 s ends before the evaluation window",)),
    ("reproduce-old-study", ["reproduce", "--out", "{d}/r"], {"r": None, "r/summary.json": "{}"}, 2,
     ("is not empty", "--overwrite")),
    ("safety-too-short", ["safety", "--duration", "1", "--out", "{d}/s"], {}, 2,
     ("--duration", "multibody.fall_at_s")),
    ("validate-params-missing", ["validate", "--params", "{d}/nope.toml", "--out", "{d}/v"], {}, 2,
     ("nope.toml", "does not exist")),
    # -- the hostile cases of the verdicts issue ----------------------------------------
    ("sweep-grid-1e9", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--serial"],
     {"s.toml": '[[axis]]\nname = "device.rope_stiffness_n_per_m"\ngrid = { start = 1e5, stop = 1e6, num = 1000000000 }\n'}, 2,
     ("grid.num = 1000000000", "1000000 points")),
    ("sweep-draws-1e9", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--serial"],
     {"s.toml": '[campaign]\ndraws = 1000000000\n[[axis]]\nname = "device.rope_stiffness_n_per_m"\nuniform = { low = 1e5, high = 1e6 }\n'}, 2,
     ("1000000000 points", "campaign.draws")),
    ("sweep-empty-spec", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--serial"], {"s.toml": ""}, 2,
     ("the spec is empty", "[[axis]]")),
    ("sweep-duration-1e9", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--serial"],
     {"s.toml": SPEC_OK.replace("duration = 0.1", "duration = 1e9")}, 2,
     ("--duration 1e+09 s", "years of wall time", "max_wall_s")),
    ("sweep-metric-unknown", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--serial", "--metric", "frob"],
     {"s.toml": SPEC_OK}, 2, ("--metric 'frob'", "rms_force_error_N")),
    ("sweep-campaign-metric-unknown", ["sweep", "{d}/s.toml", "--out", "{d}/c", "--serial"],
     {"s.toml": '[campaign]\nmetric = "frob"\n' + SPEC_OK}, 2, ("campaign.metric 'frob'",)),
    ("sim-control-rate-tiny", ["simulate", "--control-rate", "1e-300", "--out", "{d}/o"], {}, 2,
     ("--control-rate", "1..1e+08")),
    ("sim-control-rate-1e300", ["simulate", "--control-rate", "1e300", "--out", "{d}/o"], {}, 2,
     ("--control-rate", "1..1e+08")),
    ("sim-control-rate-1e12", ["simulate", "--control-rate", "1e12", "--out", "{d}/o"], {}, 2,
     ("--control-rate", "1..1e+08")),
    ("sim-design-rate-lies", ["simulate", "--params", "{d}/p.toml", "--out", "{d}/o"],
     {"p.toml": '[design]\ncontroller = ["model-based"]\ncontrol_rate_hz = 100.0\n[gains]\nlambda_a = 200.0\nk_da = 0.04\nlambda_p = 1200.0\nk_dp = 0.0035\n'}, 2,
     ("[design] control_rate_hz 100 Hz is unstable", "at least", "correct [design]")),
    ("sim-design-controller-lies", ["simulate", "--params", "{d}/p.toml", "--controller", "adaptive", "--out", "{d}/o"],
     {"p.toml": '[design]\ncontroller = ["adaptive"]\ncontrol_rate_hz = 1000.0\n[gains]\nlambda_a = 100.0\nk_da = 0.02\nlambda_p = 250.0\nk_dp = 0.003\nlambda_i_per_s2 = 30000.0\ntorque_limit_nm = 3.8\n'}, 2,
     ("--controller adaptive at [design] control_rate_hz 1000 Hz is unstable",)),
    ("sim-adaptation-force-integral", ["simulate", "--params", "rate_1khz", "--controller", "force-integral",
                                       "--adaptation", "projection", "--out", "{d}/o"], {}, 2,
     ("--adaptation", "does not adapt", "adaptive-force-integral")),
    ("sim-adaptation-model-based", ["simulate", "--adaptation", "sigma", "--out", "{d}/o"], {}, 2,
     ("--adaptation", "--controller model-based does not adapt")),
    ("study-long-duration-alone", ["study", "adaptation", "--long-duration", "10", "--out", "{d}/s"], {}, 2,
     ("--long-duration", "--long")),
    ("study-option-of-another", ["study", "adaptation", "--quick", "--out", "{d}/s"], {}, 2,
     ("does not read --quick", "valid options of this study: --mujoco")),
    ("study-rope-long", ["study", "rope", "--long", "--out", "{d}/s"], {}, 2,
     ("does not read --long", "--presets")),
    ("study-controllers-presets", ["study", "controllers", "--presets", "hmpe-6mm", "--out", "{d}/s"],
     {}, 2, ("does not read --presets", "--controllers")),
    ("stab-params-and-gainset", ["stability", "--params", "rate_2khz", "--gainset", "rate_5khz", "--out", "{d}/s"],
     {}, 2, ("--params", "--gainset", "give one of them")),
    ("inspect-damaged-summary", ["inspect", "{summary}"], {}, 2, ("summary section", "CRC")),
]

#: Names of files that claim a result.
CLAIMS = ("metrics.json", "manifest.json", "summary.json", "report.json", "safety.json",
          "stability.json", "adaptation.json", "results.csv", "results.parquet", "timeseries.csv",
          "run.mcap")


@pytest.fixture(scope="module")
def mcaps(tmp_path_factory):
    """A real run.mcap, a truncated copy and a copy with a damaged chunk."""
    from bws_mj.params import load_params
    from bws_mj.runner import run_and_save
    from bws_mj.scenarios import Scenario

    d = tmp_path_factory.mktemp("mcaps")
    run_and_save(
        RunSpec.of(load_params("rate_2khz"), Scenario("constant", "full", 1.0), "model-based"),
        out=d / "run",
    )
    data = (d / "run" / "run.mcap").read_bytes()
    (d / "cut.mcap").write_bytes(data[: len(data) // 2])
    bad = bytearray(data)
    i = len(bad) // 3
    bad[i] ^= 0xFF
    bad[i + 1] ^= 0xFF
    (d / "damaged.mcap").write_bytes(bytes(bad))
    # 16 letters of the summary's first schema turned to the other case: still readable
    # records, but not the bytes the footer's summary CRC covers
    summ = bytearray(data)
    start = int.from_bytes(summ[-8 - 20 : -8 - 12], "little")
    j, n = summ.index(b'"description"', start), 0
    while n < 16:
        if chr(summ[j]).isalpha():
            summ[j] ^= 0x20
            n += 1
        j += 1
    (d / "summary.mcap").write_bytes(bytes(summ))
    return {"run": str(d / "run" / "run.mcap"), "cut": str(d / "cut.mcap"),
            "damaged": str(d / "damaged.mcap"), "summary": str(d / "summary.mcap")}


def _snapshot(root: Path) -> dict[str, bytes | None]:
    return {p.relative_to(root).as_posix(): (p.read_bytes() if p.is_file() else None)
            for p in root.rglob("*")}


@pytest.mark.parametrize("argv,files,code,needles", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_refused_clearly_and_writes_nothing(tmp_path, capsys, mcaps, argv, files, code,
                                                         needles):
    for name, text in files.items():
        p = tmp_path / name
        if text is None:
            p.mkdir(parents=True, exist_ok=True)
        else:
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text)
    before = _snapshot(tmp_path)
    args = [a.format(d=tmp_path, **mcaps) for a in argv]
    try:
        got = cli.main(args)
    except SystemExit as exc:  # argparse's own exit (usage errors)
        got = exc.code
    out, err = capsys.readouterr()
    assert got == code, (got, err)
    assert "Traceback" not in err + out
    for n in needles:
        assert n in err, (n, err)
    after = _snapshot(tmp_path)
    assert after == before, sorted(set(after) - set(before))  # nothing written, nothing changed
    for p in tmp_path.rglob("*"):  # and no file claims a result (what the case made is not one)
        if p.name in CLAIMS and p.relative_to(tmp_path).as_posix() not in files:
            raise AssertionError(f"{p} claims a result")


def test_the_battery_has_at_least_60_cases():
    assert len(CASES) >= 60
    assert len({c[0] for c in CASES}) == len(CASES)
    commands = {c[1][0] for c in CASES}
    assert commands >= {"simulate", "render", "export", "inspect", "stability", "params", "sweep",
                        "study", "layout"}


def test_the_one_run_the_battery_made_is_whole(mcaps):
    from bws_mj.rundir import verify_manifest

    run = Path(mcaps["run"]).parent
    assert verify_manifest(run) == []
    assert json.loads((run / "metrics.json").read_text())["ended"] == "completed"
