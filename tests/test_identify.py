"""bws identify and the identification experiment (--reference chirp / prbs).

Oracles: the identification model against the lumped plant's compiled loop (two
formulations of Eq. (1) agreeing on a logged run), the targets of a fit to a chirp log with
1 N RMS force noise against the values that made the log, intervals against a longer log,
the references' derivatives against finite differences, the PRBS's m-sequence property.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from analysis import identify as idf
from bws_mj.cli import main
from bws_mj.errors import ParameterError
from bws_mj.params import ParamSet, load_params
from bws_mj.scenarios import PRBS_LENGTH, Scenario, prbs_sequence, reference_series

NOISE_N = 1.0  # RMS force noise added to the log's force_measured_N (a load cell's)


@pytest.fixture(scope="module")
def chirp_run(tmp_path_factory):
    """A 10 s chirp log of the lumped plant at 5 kHz (rate_5khz gains, logged every period),
    and a copy of it whose measured force carries 1 N RMS of white noise (seeded)."""
    root = tmp_path_factory.mktemp("ident")
    clean = root / "clean"
    code = main(["simulate", "--reference", "chirp", "--params", "rate_5khz", "--duration", "10",
                 "--log-rate", "5000", "--out", str(clean), "--deterministic"])
    assert code == 0
    noisy = root / "noisy"
    noisy.mkdir()
    shutil.copy(clean / "metrics.json", noisy / "metrics.json")
    lines = (clean / "timeseries.csv").read_text().splitlines()
    j = lines[0].split(",").index("force_measured_N")
    rng = np.random.default_rng(20261223)
    out = [lines[0]]
    for line in lines[1:]:
        f = line.split(",")
        f[j] = repr(float(f[j]) + rng.normal(0.0, NOISE_N))
        out.append(",".join(f))
    (noisy / "timeseries.csv").write_text("\n".join(out) + "\n")
    return clean, noisy


def test_model_is_the_lumped_plant(chirp_run):
    """The fit's model (its own discretization, open loop from the first row under the logged
    torque) reproduces the closed-loop run of the compiled lumped plant."""
    clean, _ = chirp_run
    log = idf.read_log(clean)
    params = load_params("rate_5khz")
    sim = idf.simulate(params, log)
    c = log.columns
    # Within what the CSV's 10 significant digits of the torque leave over 50000 steps.
    assert np.max(np.abs(sim[0] - c["force_measured_N"])) < 1e-3  # N, of a 200-400 N force
    assert np.max(np.abs(sim[1] - c["motor_angle_rad"])) < 1e-6  # rad, of a 5 rad swing
    assert np.max(np.abs(sim[2] - c["motor_velocity_rad_per_s"])) < 1e-4  # rad/s, of 300
    # The chirp keeps the rope in its band after settling, never slack.
    after = log.t > 1.0
    assert 190.0 < c["force_N"][after].min() and c["force_N"][after].max() < 410.0


def test_the_fit_s_matrix_exponential_is_scipy_s():
    import scipy.linalg

    rng = np.random.default_rng(3)
    for scale in (1e-3, 0.4, 3.0, 40.0):
        a = rng.normal(size=(9, 9)) * scale
        ref = scipy.linalg.expm(a)
        assert np.allclose(idf.expm_small(a), ref, rtol=1e-11, atol=1e-13 * np.abs(ref).max())


def _start_file(tmp_path, factor):
    dev = ParamSet().device
    f = tmp_path / "start.toml"
    f.write_text(
        "[device]\n"
        f"rope_stiffness_n_per_m = {dev.rope_stiffness_n_per_m * factor}\n"
        f"spring_stiffness_n_per_m = {dev.spring_stiffness_n_per_m / factor}\n"
        f"spring_damping_ns_per_m = {dev.spring_damping_ns_per_m * factor}\n"
        f"rotor_inertia_kgm2 = {dev.rotor_inertia_kgm2 / factor}\n"
    )
    return f


def test_targets_from_a_10s_chirp_with_1n_noise(chirp_run, tmp_path, capsys):
    """k_l and k_s within 2 %, b_s and I_Z within 10 %, each inside its 95 % interval, from
    start values 30 % off; identified.toml loads as a params file with the fitted values."""
    _, noisy = chirp_run
    out = tmp_path / "id"
    code = main(["identify", str(noisy), "--params", str(_start_file(tmp_path, 1.3)),
                 "--fit", "k_l,k_s,b_s,I_Z", "--out", str(out), "--no-plots"])
    assert code == 0, capsys.readouterr().err
    rep = json.loads((out / "identify.json").read_text())
    true = ParamSet().device
    for name, field, tol in (("k_l", "rope_stiffness_n_per_m", 0.02),
                             ("k_s", "spring_stiffness_n_per_m", 0.02),
                             ("b_s", "spring_damping_ns_per_m", 0.10),
                             ("I_Z", "rotor_inertia_kgm2", 0.10)):
        r = rep["parameters"][name]
        v = getattr(true, field)
        assert abs(r["value"] - v) <= tol * v, (name, r)
        assert r["ci95"][0] < r["value"] < r["ci95"][1]
    assert rep["rms_residual"]["force"] == pytest.approx(NOISE_N, rel=0.05)
    fitted = load_params(out / "identified.toml")
    assert fitted.device.rope_stiffness_n_per_m == pytest.approx(rep["parameters"]["k_l"]["value"])
    md = (out / "identify.md").read_text()
    assert "| k_l | device.rope_stiffness_n_per_m [N/m] |" in md and "## Correlations" in md
    text = (out / "identified.toml").read_text()
    assert rep["run_id"] in text and "95 % interval" in text


def _white(rng, n):
    return rng.normal(0.0, NOISE_N, n)


def _coloured(rng, n, rho=0.8):
    """Returns AR(1) noise of 1 N RMS, e[k] = rho e[k-1] + w[k] (a load cell's filter)."""
    from scipy.signal import lfilter

    w = rng.normal(0.0, NOISE_N * np.sqrt(1.0 - rho * rho), n + 500)
    return lfilter([1.0], [1.0, -rho], w)[500:]


def _coverage(base, names, draws, channels, noise=_white):
    """Returns (d2 (draws,), inside (P,), fits) of fits of ``names`` to ``draws`` noise draws
    (1 N RMS, seeds 500..) of the log ``base``: each draw's squared Mahalanobis distance of
    the true values from the fit under its reported covariance, and how many draws' 95 %
    intervals hold each true value."""
    params = load_params("rate_5khz")
    true = np.array([getattr(getattr(params, idf.FIT_PARAMS[n].section), idf.FIT_PARAMS[n].field)
                     for n in names])
    d2, inside, fits = [], np.zeros(len(names), int), []
    for seed in range(draws):
        cols = dict(base.columns)
        rng = np.random.default_rng(500 + seed)
        cols["force_measured_N"] = cols["force_measured_N"] + noise(rng, base.t.size)
        log = idf.Log(t=base.t, columns=cols, period_s=base.period_s, run_id="test", source="test")
        r = idf.fit(params, log, names, channels=channels)
        lo, hi = r.interval()
        inside += (lo <= true) & (true <= hi)
        cov = r.corr * np.outer(r.std, r.std)
        e = r.value - true
        d2.append(float(e @ np.linalg.solve(cov, e)))
        fits.append(r)
    return np.array(d2), inside, fits


def test_the_95_percent_intervals_cover_the_true_values(chirp_run):
    """Over 30 noise draws of a 1 s window of the chirp log (7-8 s: the sweep at 40-130 Hz,
    around the trolley-2 mode), the reported covariance is the spread of the fitted values:
    the sum of the draws' squared Mahalanobis distances is chi^2 with 30 x 4 degrees of
    freedom (inside its 0.1-99.9 % quantiles, 78-174, for a correct covariance; intervals
    half as wide give 4x the sum and fail, which the test checks too), and each 95 % interval
    holds its true value in at least 24 of 30 draws (a correct interval fails that with
    p = 0.003). The intervals before the initial state was fitted failed both: k_s inside
    in 16 of 30, a sum of about 500."""
    from scipy.stats import chi2

    clean, _ = chirp_run
    base = idf.read_log(clean, start_s=7.0, end_s=8.0)
    names = ["k_l", "k_s", "b_s", "I_Z"]
    d2, inside, fits = _coverage(base, names, 30, ["force"])
    lo, hi = chi2.ppf([0.001, 0.999], d2.size * len(names))
    assert lo < d2.sum() < hi, (d2.sum(), lo, hi)
    assert not lo < 4.0 * d2.sum() < hi  # intervals half as wide: the check has the power
    assert np.all(inside >= 24), dict(zip(names, inside))
    # Each value within the tolerances (2 % k_l, k_s; 10 % b_s, I_Z) in every draw.
    dev = ParamSet().device
    true = np.array([dev.rope_stiffness_n_per_m, dev.spring_stiffness_n_per_m,
                     dev.spring_damping_ns_per_m, dev.rotor_inertia_kgm2])
    err = np.abs(np.array([r.value for r in fits]) - true) / true
    assert np.all(err <= np.array([0.02, 0.02, 0.1, 0.1])), err.max(axis=0)


def test_coloured_noise_widens_the_intervals_as_much_as_it_should(chirp_run):
    """AR(1) force noise (rho = 0.8, 1 N RMS: 9x the white noise's power at low frequency):
    the reported (HAC) covariance holds the spread of 30 draws (the chi^2 and coverage
    checks above); the white-noise formula alone does not (its squared errors over its
    variances sum to about 6-9 per parameter and draw, not 1)."""
    from scipy.stats import chi2

    clean, _ = chirp_run
    base = idf.read_log(clean, start_s=7.0, end_s=8.0)
    names = ["k_l", "k_s", "b_s", "I_Z"]
    d2, inside, fits = _coverage(base, names, 30, ["force"], noise=_coloured)
    lo, hi = chi2.ppf([0.001, 0.999], d2.size * len(names))
    assert lo < d2.sum() < hi, (d2.sum(), lo, hi)
    assert np.all(inside >= 24), dict(zip(names, inside))
    assert all(r.hac_lag > 10 and np.all(r.std > 1.5 * r.std_white) for r in fits)
    true = _true(names)
    white = sum(float(np.sum((r.value - true) ** 2 / r.std_white ** 2)) for r in fits)
    assert white > 2.0 * hi, white  # the white-noise intervals alone: far too narrow


def _true(names):
    p = ParamSet()
    return np.array([getattr(getattr(p, idf.FIT_PARAMS[n].section), idf.FIT_PARAMS[n].field)
                     for n in names])


def test_intervals_shrink_with_a_longer_log(chirp_run):
    _, noisy = chirp_run
    params = load_params("rate_5khz")
    short = idf.fit(params, idf.read_log(noisy, start_s=1.0, end_s=3.0), ["k_l", "k_s"],
                    channels=["force"])
    long_ = idf.fit(params, idf.read_log(noisy, start_s=1.0, end_s=9.0), ["k_l", "k_s"],
                    channels=["force"])
    assert np.all(long_.std < 0.8 * short.std), (short.std, long_.std)
    for r in (short, long_):
        lo, hi = r.interval()
        assert np.all(lo > 0) and np.all(hi > lo)


def test_run_mcap_and_timeseries_csv_give_the_same_fit(chirp_run):
    """The same run read from its run.mcap and from its timeseries.csv: the same run id and
    rows, and the same fitted values (to what the two files' number formats leave)."""
    clean, _ = chirp_run
    params = load_params("rate_5khz")
    fits = []
    for path in (clean / "run.mcap", clean / "timeseries.csv"):
        log = idf.read_log(path, start_s=1.0, end_s=3.0)
        fits.append((log.run_id, log.t.size, idf.fit(params, log, ["k_l", "k_s"])))
    (id_a, n_a, a), (id_b, n_b, b) = fits
    assert id_a == id_b and n_a == n_b == 10001
    assert np.allclose(a.value, b.value, rtol=1e-5)


def test_a_parameter_the_log_does_not_excite_is_named(chirp_run, tmp_path):
    """Trolley-2 viscous friction (0 in the lumped plant) seen through 0.1 s of noisy force
    only: the trolley's mm/s speeds give it too little effect to tell it from nothing (a
    95 % half-interval of about its typical 10 N s/m); it is named, not hidden."""
    _, noisy = chirp_run
    log = idf.read_log(noisy, start_s=2.0, end_s=2.1)
    r = idf.fit(load_params("rate_5khz"), log, ["b_w"], channels=["force"])
    assert "b_w" in r.weak
    idf.write_report(r, log, tmp_path, params_label="test", plots=True)
    md = (tmp_path / "identify.md").read_text()
    assert "b_w is not excited enough by this log" in md
    assert "NOT IDENTIFIED WELL" in (tmp_path / "identified.toml").read_text()
    assert (tmp_path / "residual_spectrum.png").stat().st_size > 1000


def test_a_measurement_delay_of_one_period_is_identified(chirp_run):
    """The clean log's measurements shifted by one row (what the MuJoCo plant's
    --measurement-delay does): the fitted delay is one log period, 200 us."""
    clean, _ = chirp_run
    base = idf.read_log(clean, end_s=3.0)
    cols = dict(base.columns)
    for c in ("force_measured_N", "motor_angle_rad", "motor_velocity_rad_per_s"):
        cols[c] = np.concatenate([cols[c][:1], cols[c][:-1]])
    log = idf.Log(t=base.t, columns=cols, period_s=base.period_s, run_id="test", source="test")
    r = idf.fit(load_params("rate_5khz"), log, ["delay"])
    assert r.value[0] == pytest.approx(base.period_s, rel=1e-3)
    assert "delay" not in r.weak


def test_a_model_that_cannot_match_the_log_is_said_so(chirp_run, tmp_path):
    """k_s held at twice its value: k_l alone cannot make up for it; the report says the
    model does not match the log instead of presenting narrow intervals as the answer."""
    _, noisy = chirp_run
    log = idf.read_log(noisy, start_s=1.0, end_s=2.0)
    p = load_params("rate_5khz").replace({"device": {"spring_stiffness_n_per_m": 193600.0}})
    r = idf.fit(p, log, ["k_l"], channels=["force"])
    rep = idf.write_report(r, log, tmp_path, params_label="test", plots=False)
    assert rep["model_mismatch"] and r.rms["force"] > 3 * p.identify.force_sigma_n
    assert "The model does not match the log" in (tmp_path / "identify.md").read_text()


# -- bad input ---------------------------------------------------------------------------


def _run(args, capsys):
    code = main(["identify", *args])
    return code, capsys.readouterr().err


def _edit_csv(src, dst, *, drop=None, nan_at=None):
    dst.mkdir()
    lines = (src / "timeseries.csv").read_text().splitlines()[:2000]
    hdr = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    if drop:
        j = hdr.index(drop)
        hdr.pop(j)
        for r in rows:
            r.pop(j)
    if nan_at:
        j = hdr.index(nan_at)
        rows[100][j] = "nan"
    (dst / "timeseries.csv").write_text("\n".join(",".join(x) for x in [hdr, *rows]) + "\n")
    return dst


def test_bad_input_exits_2(chirp_run, tmp_path, capsys):
    clean, _ = chirp_run
    out = str(tmp_path / "o")
    code, err = _run([str(_edit_csv(clean, tmp_path / "a", drop="torso_z_m")), "--fit", "k_l",
                      "--out", out], capsys)
    assert code == 2 and "lacks column(s) torso_z_m" in err and "the fit needs" in err
    code, err = _run([str(_edit_csv(clean, tmp_path / "b", nan_at="torque_Nm")), "--fit", "k_l",
                      "--out", out], capsys)
    assert code == 2 and "column torque_Nm is NaN" in err
    code, err = _run([str(clean), "--fit", "k_l,stiffness", "--out", out], capsys)
    assert code == 2 and "unknown parameter(s) stiffness" in err and "k_s, b_s, I_Z" in err
    code, err = _run([str(clean), "--fit", "k_l", "--bounds", "k_l=2e6:3e6", "--out", out], capsys)
    assert code == 2 and "exclude its start value 1e+06" in err
    code, err = _run([str(tmp_path / "none"), "--fit", "k_l", "--out", out], capsys)
    assert code == 2 and "does not exist" in err
    code, err = _run([str(clean), "--fit", "k_l", "--channels", "force,torque", "--out", out],
                     capsys)
    assert code == 2 and "unknown channel(s) torque" in err
    assert "Traceback" not in err and not (tmp_path / "o").exists()


def test_a_fit_that_does_not_converge_exits_3(chirp_run, tmp_path, capsys):
    clean, _ = chirp_run
    f = tmp_path / "p.toml"
    f.write_text("[device]\nrope_stiffness_n_per_m = 3.0e5\nspring_stiffness_n_per_m = 3.0e5\n"
                 "[identify]\nmax_evaluations = 1\nbound_ratio = 100.0\n")
    out = tmp_path / "o"
    code, err = _run([str(clean), "--params", str(f), "--fit", "k_l,k_s", "--end", "2",
                      "--out", str(out)], capsys)
    assert code == 3 and "did not converge" in err and "the best point reached: k_l = " in err
    assert not out.exists()  # nothing that looks like a converged fit


# -- the identification experiment -------------------------------------------------------


@pytest.mark.parametrize("ref", ["chirp", "prbs"])
def test_identification_references(ref):
    p = ParamSet()
    r = p.reference
    sv = Scenario(ref, "full", 10.0).vector(p)
    t = np.arange(0.0, 3.0, 1e-5) if ref == "chirp" else np.arange(0.0, 10.0, 1e-4)
    f = reference_series(t, sv)
    after = t >= r.ident_settle_s
    assert np.all(f[~after, 0] == r.ident_mean_force_n)
    lo, hi = r.ident_mean_force_n - r.ident_amplitude_n, r.ident_mean_force_n + r.ident_amplitude_n
    assert f[:, 0].min() >= lo - 1e-9 and f[:, 0].max() <= hi + 1e-9
    if ref == "chirp":  # the derivatives are those of the force (central differences)
        sl = slice(int(2.0 / 1e-5), int(2.01 / 1e-5))
        d1 = np.gradient(f[:, 0], t)[sl]
        assert np.max(np.abs(d1 - f[sl, 1])) < 1e-3 * np.max(np.abs(f[sl, 1]))
        d2 = np.gradient(f[:, 1], t)[sl]
        assert np.max(np.abs(d2 - f[sl, 2])) < 1e-3 * np.max(np.abs(f[sl, 2]))
    else:
        levels = set(np.round(f[after, 0], 9))
        assert levels == {lo, hi}


def test_prbs_is_a_maximum_length_sequence():
    s = prbs_sequence()
    assert s.size == PRBS_LENGTH == 1023 and s.sum() == 1.0
    ac = [float(np.dot(s, np.roll(s, k))) for k in range(1, PRBS_LENGTH)]
    assert set(ac) == {-1.0}


def test_a_band_that_would_slacken_the_rope_is_refused():
    with pytest.raises(ParameterError, match="would slacken the rope"):
        ParamSet().replace({"reference": {"ident_amplitude_n": 280.0}})


@pytest.mark.slow
def test_round_trip_on_the_rich_model(tmp_path):
    """The rich model (sectioned polyester-6mm rope, sheaves with bearing friction, rope
    damping, force noise) runs a 3 s chirp; the lumped model identified from its log predicts
    the rich model's force on a 2 s PRBS run within 2 % RMS of the mean force, and an lqg set
    designed on it holds the rich model's force (short logs: benchmarks/roundtrip_identify.py
    runs the 10 s ones and 20 s of verification)."""
    p = load_params("rate_5khz_rope").replace(
        {"reference": {"chirp_period_s": 2.5, "ident_settle_s": 0.5}})
    pfile = tmp_path / "rich.toml"
    pfile.write_text(p.to_toml())
    rich = ["--plant", "mujoco", "--rope", "sectioned", "--rope-preset", "polyester-6mm",
            "--pulley-inertia", "--bearing-friction", "--rope-damping", "--force-noise",
            "--params", str(pfile), "--log-rate", "5000"]
    # An excitation run is not a tracking run: its verdict may be failed (exit 3: the set
    # force's 200 Hz content is not tracked, and the torque it asks for is over the servo's
    # limit, which the log of an unlimited plant still identifies); it must have completed.
    assert main(["simulate", *rich, "--reference", "chirp", "--duration", "3", "--seed", "1",
                 "--out", str(tmp_path / "chirp")]) in (0, 3)
    assert json.loads((tmp_path / "chirp" / "metrics.json").read_text())["ended"] == "completed"
    assert main(["identify", str(tmp_path / "chirp"), "--params", str(pfile), "--fit",
                 "k_l,k_s,b_s,m_w,b_l", "--bounds", "k_l=1e4:1e7", "--start", "0.25",
                 "--out", str(tmp_path / "id"), "--no-plots"]) == 0
    assert main(["simulate", *rich, "--reference", "prbs", "--duration", "2", "--seed", "2",
                 "--out", str(tmp_path / "prbs")]) in (0, 3)
    assert json.loads((tmp_path / "prbs" / "metrics.json").read_text())["ended"] == "completed"
    fitted = load_params(tmp_path / "id" / "identified.toml")
    # The identified rope is the polyester one (EA_dyn / L0 = 5.67e4 N/m), not Table 1's.
    assert 3e4 < fitted.device.rope_stiffness_n_per_m < 8e4
    log = idf.read_log(tmp_path / "prbs", start_s=0.25)
    sim = idf.simulate(fitted, log)[0]
    true = log.columns["force_N"]
    rms = float(np.sqrt(np.mean((sim - true) ** 2)))
    assert rms <= 0.02 * float(np.mean(true)), (rms, float(np.mean(true)))
    # ... and an lqg set designed on the identified parameters for a 1 kHz drive with one
    # period of delay holds the force on the rich model (the issue-22 target, 6 N max from
    # 5 s on, over a 6 s run here; the benchmark runs 20 s).
    assert main(["design", "--params", str(tmp_path / "id" / "identified.toml"),
                 "--controller", "lqg", "--control-rate", "1000", "--delay-periods", "1",
                 "--no-plots", "--no-simulate", "--out", str(tmp_path / "design")]) == 0
    code = main(["simulate", *rich[:-4], "--params", str(tmp_path / "design" / "gainset.toml"),
                 "--controller", "lqg", "--control-rate", "1000", "--measurement-delay",
                 "--compensation", "partial", "--duration", "6", "--seed", "3", "--no-mcap",
                 "--out", str(tmp_path / "verify")])
    m = json.loads((tmp_path / "verify" / "metrics.json").read_text())
    assert code in (0, 1) and m["verdict"] in ("ok", "degraded"), (code, m["verdict"])
    assert 0.0 < m["max_force_error_N"] <= 6.0, m["max_force_error_N"]


# -- the MuJoCo plant (--plant mujoco) ----------------------------------------------------


@pytest.fixture(scope="module")
def mujoco_friction_run(tmp_path_factory):
    """A 0.7 s chirp log of the MuJoCo plant with friction (2 N on each rail, 0.02 N m on the
    screw), the sweep over 0.6 s from 0.1 s on; and start values 2.5x off."""
    root = tmp_path_factory.mktemp("ident_mj")
    p = load_params("rate_5khz").replace(
        {"reference": {"chirp_period_s": 0.6, "ident_settle_s": 0.1}})
    pfile = root / "p.toml"
    pfile.write_text(p.to_toml())
    run = root / "run"
    assert main(["simulate", "--plant", "mujoco", "--friction", "--reference", "chirp",
                 "--params", str(pfile), "--duration", "0.7", "--log-rate", "5000",
                 "--out", str(run)]) in (0, 1)
    start = root / "start.toml"
    start.write_text(p.replace({"multibody": {"rail_friction_n": 5.0,
                                              "screw_friction_nm": 0.05}}).to_toml())
    return run, pfile, start


def test_the_mujoco_rollout_is_the_plant_s_run(mujoco_friction_run):
    """mujoco.rollout of the log's plant under the logged torque and torso height
    reproduces the compiled loop's run (two paths through the same MjModel)."""
    from analysis import identify_mujoco as im

    run, pfile, _ = mujoco_friction_run
    log = idf.read_log(run)
    opts = im._plant_options(log)
    sim = im.MujocoRollout(log, opts, load_params(pfile))(load_params(pfile))
    c = log.columns
    # Within what the CSV's 10 significant digits of the torque leave.
    assert np.max(np.abs(sim[0] - c["force_N"])) < 1e-3  # N, of a 200-400 N force
    assert np.max(np.abs(sim[1] - c["motor_angle_rad"])) < 1e-6  # rad
    assert np.max(np.abs(sim[2] - c["motor_velocity_rad_per_s"])) < 1e-3  # rad/s


def test_the_mujoco_plant_s_friction_is_identified(mujoco_friction_run, tmp_path, capsys):
    """--plant mujoco recovers MuJoCo's friction loss (2 N per rail, 0.02 N m on the screw)
    from start values 2.5x off, each inside its 95 % interval; the lumped model's Coulomb
    term cannot (MuJoCo's friction is a soft constraint, see docs/guide/identify.md)."""
    run, _, start = mujoco_friction_run
    out = tmp_path / "id"
    code = main(["identify", str(run), "--plant", "mujoco", "--params", str(start),
                 "--fit", "F_rail,tau_screw", "--out", str(out), "--no-plots"])
    assert code == 0, capsys.readouterr().err
    rep = json.loads((out / "identify.json").read_text())
    assert rep["plant"] == "mujoco"
    for name, v in (("F_rail", 2.0), ("tau_screw", 0.02)):
        r = rep["parameters"][name]
        assert abs(r["value"] - v) <= 0.01 * v, (name, r)
        assert r["ci95"][0] <= v <= r["ci95"][1], (name, r)
    fitted = load_params(out / "identified.toml")
    assert fitted.multibody.rail_friction_n == pytest.approx(rep["parameters"]["F_rail"]["value"])
    # The lumped fit of the same log leaves a mismatch, and the report says the friction
    # terms are not the device's.
    code = main(["identify", str(run), "--params", str(start), "--fit", "tau_c,F_c",
                 "--channels", "force", "--start", "0.1", "--out", str(tmp_path / "lp"),
                 "--no-plots"])
    rep = json.loads((tmp_path / "lp" / "identify.json").read_text())
    assert code == 0 and rep["model_mismatch"] and "--plant mujoco" in rep["friction_warning"]
    md = (tmp_path / "lp" / "identify.md").read_text()
    assert "The friction terms are not the device's" in md


def test_bad_input_of_the_mujoco_path_exits_2(chirp_run, mujoco_friction_run, tmp_path, capsys):
    clean, _ = chirp_run
    run, pfile, _ = mujoco_friction_run
    out = str(tmp_path / "o")
    code, err = _run([str(clean), "--plant", "mujoco", "--fit", "m_w", "--out", out], capsys)
    assert code == 2 and "not of a MuJoCo plant run" in err
    code, err = _run([str(run), "--plant", "mujoco", "--fit", "F_c", "--out", out], capsys)
    assert code == 2 and "unknown parameter(s) F_c of the mujoco plant" in err and "F_rail" in err
    sect = tmp_path / "sect"
    shutil.copytree(run, sect)
    m = json.loads((sect / "metrics.json").read_text())
    m["plant_options"]["rope"] = "sectioned"
    (sect / "metrics.json").write_text(json.dumps(m))
    code, err = _run([str(sect), "--plant", "mujoco", "--params", str(pfile), "--fit", "m_w",
                      "--out", out], capsys)
    assert code == 2 and "sectioned rope" in err and "mj_step1 and mj_step2" in err
    m["plant_options"]["rope"] = "tendon"
    m["plant_options"]["rope_damping"] = True
    (sect / "metrics.json").write_text(json.dumps(m))
    code, err = _run([str(sect), "--plant", "mujoco", "--params", str(pfile), "--fit", "m_w",
                      "--out", out], capsys)
    assert code == 2 and "rope_damping" in err
    code, err = _run([str(run), "--plant", "mujoco", "--params", str(pfile), "--fit", "m_w",
                      "--start", "0.2", "--end", "0.1", "--out", out], capsys)
    assert code == 2
    assert "Traceback" not in err and not (tmp_path / "o").exists()
