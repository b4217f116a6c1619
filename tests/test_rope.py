"""The sectioned rope (issue 16) against closed forms (docs/rope_model.md, "Sectioned rope"):
with every rope effect off it is the single tendon; a pulley's bearing
friction and inertia show as the tension difference across it; a section's static stretch is
T L_i / EA; the fibre law's small-signal stiffness is A + B T_mean; permanent elongation
follows the highest mean tension; bad input is refused before any simulation."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from bws_mj.errors import ParameterError, ScenarioError
from bws_mj.loop import simulate
from bws_mj.params import ParamSet, load_params
from bws_mj.plants.mujoco.model import ROPE_SPANS, ModelOptions, build_model
from bws_mj.plants.mujoco.plant import MujocoPlant
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from tests.conftest import run_bws

P = ParamSet()
H = 5e-5  # one physics step per control period in the held-trolley tests
SECT = {"rope": "sectioned"}


def _pose(plant: MujocoPlant, x_w: float, z: float) -> None:
    m, d = plant.model, plant.data
    plant.reset(np.zeros(3))
    d.qpos[m.jnt_qposadr[m.joint("xw").id]] = x_w
    mid = m.body_mocapid[m.body("torso").id]
    d.mocap_pos[mid, 2] = m.body_pos[m.body("torso").id, 2] + z
    mujoco.mj_forward(m, d)


def test_sections_add_up_to_the_tendon_path():
    """The three straight runs plus the wrapped arcs are the rope tendon's length (2:1 kept)."""
    m = build_model(P, options=ModelOptions(rope="sectioned", visual=False))
    d = mujoco.MjData(m)
    arcs = math.pi * 0.04 + 0.5 * math.pi * 0.04  # half wrap moving, quarter wrap fixed (bws.xml)
    mid = m.body_mocapid[m.body("torso").id]
    for x_w, z in ((0.0, 0.0), (0.031, -0.017), (-0.012, 0.043)):
        d.qpos[m.jnt_qposadr[m.joint("xw").id]] = x_w
        d.mocap_pos[mid, 2] = m.body_pos[m.body("torso").id, 2] + z
        mujoco.mj_forward(m, d)
        spans = sum(d.ten_length[m.tendon(n).id] for n in ROPE_SPANS)
        assert spans + arcs == pytest.approx(d.ten_length[m.tendon("rope").id], abs=1e-12)


@pytest.mark.parametrize("x_w,z", [(2e-4, 0.0), (3e-4, 1e-4), (1e-4, -2e-4)])
def test_static_force_equals_the_tendon(x_w, z):
    tendon, sect = MujocoPlant(P, H), MujocoPlant(P, H, **SECT)
    forces = []
    for pl in (tendon, sect):
        _pose(pl, x_w, z)
        forces.append(pl.rope_force_n())
    assert forces[0] == pytest.approx(P.device.rope_stiffness_n_per_m * (2 * x_w - z), rel=1e-9)
    assert forces[1] == pytest.approx(forces[0], rel=1e-6)
    np.testing.assert_allclose(sect.section_tensions_n(), forces[0], rtol=1e-6)


def test_closed_loop_equals_the_tendon():
    """Shortened paper scenario (2 s of partial compensation), both controllers, 2 kHz sets."""
    sc = Scenario("constant", "partial", 2.0)
    for ctl, gains in (("model-based", "rate_2khz"), ("adaptive", "adaptive_2khz")):
        g = load_params(gains)
        a = simulate(RunSpec.of(g, sc, ctl, plant="mujoco", control_rate_hz=2000), progress=False)
        b = simulate(
            RunSpec.of(g, sc, ctl, plant="mujoco", control_rate_hz=2000, plant_options=dict(SECT)),
            progress=False,
        )
        assert a.metrics["ended"] == b.metrics["ended"] == "completed"
        rms = float(np.sqrt(np.mean((a["force_N"] - b["force_N"]) ** 2)))
        assert rms <= 1e-3 * g.reference.constant_force_n, (ctl, rms)


def _held(params: ParamSet, *, v: float = 0.0, acc: float = 0.0, dur: float = 0.2,
          **opts) -> tuple[MujocoPlant, np.ndarray]:
    """Returns the plant and rows (t, T0, T1, T2, omega_fixed) with the drive held at rest and
    the harness moved by z = v t + a t^2 / 2: the rope runs over the pulleys."""
    pl = MujocoPlant(params, H, rope="sectioned", pulley_inertia=True, **opts)
    m, d = pl.model, pl.data
    pl.reset(np.zeros(3))
    held = [(m.jnt_qposadr[m.joint(n).id], m.jnt_dofadr[m.joint(n).id]) for n in ("xw", "x1", "motor")]
    vf = m.jnt_dofadr[m.joint("pulley_fixed_turn").id]
    rows = []
    for k in range(round(dur / H)):
        t0, t1 = k * H, (k + 1) * H
        z0, z1 = v * t0 + 0.5 * acc * t0 * t0, v * t1 + 0.5 * acc * t1 * t1
        pl.measure(np.array([z0, v + acc * t0, acc]))
        rows.append((t0, *pl.section_tensions_n(), d.qvel[vf]))
        pl.advance(0.0, z0, z1)
        for q, dof in held:
            d.qpos[q] = 0.0
            d.qvel[dof] = 0.0
    return pl, np.array(rows)


def test_bearing_friction_tension_difference_is_tau_over_r():
    tau = 0.2
    p = P.replace({"rope": {"bearing_friction_nm": tau, "bearing_viscous_nms": 1e-12},
                   "multibody": {"rope_damping_ns_per_m": 300.0}})
    pl, rows = _held(p, v=-0.003, bearing_friction=True, rope_damping=True)
    late = rows[:, 0] > 0.1
    omega = rows[late, 4]
    assert omega.min() > 0.0 and omega.std() < 1e-3 * omega.mean()  # turning steadily
    r = pl.model.geom("pulley_fixed").size[0]
    dT = rows[late, 3] - rows[late, 2]  # harness side minus drum side
    assert dT.mean() == pytest.approx(tau / r, rel=0.01)


@pytest.mark.parametrize("acc", [-0.5, -2.0])
def test_pulley_inertia_tension_difference_is_i_alpha_over_r(acc):
    p = P.replace({"multibody": {"rope_damping_ns_per_m": 300.0}})
    pl, rows = _held(p, acc=acc, rope_damping=True)
    g = pl.model.geom("pulley_fixed")
    r, w = g.size[0], 2.0 * g.size[1]
    inertia = 0.5 * (p.rope.pulley_density_kg_m3 * math.pi * r * r * w) * r * r  # solid disc
    late = rows[:, 0] > 0.1
    alpha = np.gradient(rows[:, 4], rows[:, 0])[late]
    assert alpha.mean() > 0.0
    dT = (rows[late, 3] - rows[late, 2]).mean()
    assert dT == pytest.approx(inertia * alpha.mean() / r, rel=0.01)


def test_capstan_slip_begins_at_exp_mu_theta():
    """Both pulleys held fixed, drive held, harness pulled down: the rope grips the fixed pulley
    (quarter wrap) until T_harness / T_drum-side = exp(mu pi / 2), then slips holding that."""
    mu = 0.3
    p = P.replace({"rope": {"capstan_mu": mu}})
    pl = MujocoPlant(p, H, rope="sectioned", capstan_slip=True)
    m, d = pl.model, pl.data
    held = [(m.jnt_qposadr[m.joint(n).id], m.jnt_dofadr[m.joint(n).id], q)
            for n, q in (("xw", 5e-4), ("x1", 0.0), ("motor", 0.0), ("pulley_fixed_turn", 0.0),
                         ("pulley_moving_turn", 0.0))]
    pl.reset(np.zeros(3))
    v = -0.005
    rows = []
    for k in range(3000):
        t0, t1 = k * H, (k + 1) * H
        for q, dof, val in held:
            d.qpos[q] = val
            d.qvel[dof] = 0.0
        pl.measure(np.array([v * t0, v, 0.0]))
        tens = pl.section_tensions_n()
        rows.append((tens[1], tens[2], pl.state[0]["slip"][1]))
        pl.advance(0.0, v * t0, v * t1)
    r = np.array(rows)
    limit = math.exp(mu * math.pi / 2)
    ratio = r[:, 1] / np.maximum(r[:, 0], 1e-12)
    # slip towards the harness (state slip grows) starts only once the ratio reached the limit
    onset = int(np.argmax(np.diff(r[:, 2]) > 1e-12))
    assert onset > 100 and np.all(np.diff(r[:onset, 2]) <= 1e-12)
    assert ratio[onset] == pytest.approx(limit, rel=0.02)
    assert ratio[100:onset].max() <= limit * 1.001 and ratio[onset:].max() <= limit * 1.02
    assert r[-1, 2] - r[onset, 2] > 1e-5  # and it keeps slipping while pulled


def test_static_stretch_of_each_section_is_t_l_over_ea():
    """Drive held at x_w, pulleys turning freely until at rest (bearing damping): every
    section carries k_l (2 x_w) and stretches T L_i / EA."""
    p = P.replace({"rope": {"bearing_friction_nm": 1e-9, "bearing_viscous_nms": 0.05}})
    pl = MujocoPlant(p, H, rope="sectioned", bearing_friction=True)
    m, d = pl.model, pl.data
    x_w = 2e-4
    held = [(m.jnt_qposadr[m.joint(n).id], m.jnt_dofadr[m.joint(n).id], q)
            for n, q in (("xw", x_w), ("x1", 0.0), ("motor", 0.0))]
    pl.reset(np.zeros(3))
    for k in range(4000):
        for q, dof, val in held:
            d.qpos[q] = val
            d.qvel[dof] = 0.0
        pl.measure(np.zeros(3))
        pl.advance(0.0, 0.0, 0.0)
    for q, dof, val in held:
        d.qpos[q] = val
        d.qvel[dof] = 0.0
    pl.measure(np.zeros(3))
    pc = pl.config[0]
    tens = pl.section_tensions_n()
    ea = pc["rope"]["ea"]
    np.testing.assert_allclose(tens, P.device.rope_stiffness_n_per_m * 2 * x_w, rtol=0.01)
    sm = pc["rope"]["radius"][0] * d.qpos[int(pc["adr"]["q_pulley"][0])]
    sf = pc["rope"]["radius"][1] * d.qpos[int(pc["adr"]["q_pulley"][1])]
    lu = pc["rope"]["lu"]
    unstretched = (lu[0] - sm, lu[1] + sm - sf, lu[2] + sf)
    for i, span in enumerate(ROPE_SPANS):
        path = d.ten_length[m.tendon(span).id] + pc["rope"]["arc"][i]
        stretch = path - unstretched[i]
        assert stretch == pytest.approx(tens[i] * pc["rope"]["lu"][i] / ea, rel=0.01)


def test_fibre_law_small_signal_stiffness_is_a_plus_b_t_mean():
    """A small oscillation around a held stretch: dT/de = (A + B T_mean) / L0 (a rope whose
    B T_mean is a fifth of A, so that the law's load term is seen)."""
    p = P.replace({"rope": {"mbs_n": 1.0e4, "mean_tension_time_s": 0.05}})
    pl = MujocoPlant(p, H, rope="sectioned", rope_law="fibre")
    m, d = pl.model, pl.data
    qx = m.jnt_qposadr[m.joint("xw").id]
    pl.reset(np.zeros(3))
    x0, amp, f = 1.0e-2, 1.0e-5, 200.0
    rows = []
    for k in range(8000):
        t = k * H
        d.qpos[qx] = x0 * min(1.0, t / 0.05) + (amp * math.sin(2 * math.pi * f * t) if t > 0.2 else 0.0)
        d.qvel[:] = 0.0
        pl.measure(np.zeros(3))
        rows.append((t, 2.0 * d.qpos[qx], pl.rope_force_n(), pl.state[0]["t_mean"][2]))
        pl.advance(0.0, 0.0, 0.0)
    r = np.array(rows)
    late = r[:, 0] > 0.3
    # T = c0 + c1 t + slope * e: the mean tension still creeps (a slow trend, not the law).
    basis = np.column_stack([np.ones(late.sum()), r[late, 0], r[late, 1]])
    slope = np.linalg.lstsq(basis, r[late, 2], rcond=None)[0][2]
    a, b = p.rope.fibre_ab()
    t_mean = r[late, 3].mean()
    assert b * t_mean > 0.1 * a
    assert slope == pytest.approx((a + b * t_mean) / pl.config[0]["rope"]["lu"].sum(), rel=0.01)


def test_permanent_elongation_follows_the_highest_mean_tension():
    """Hold, then relax: the rope keeps eps_p = c T_max_mean / MBS of its length; T_max_mean
    replayed here from the logged tensions with the law's low-pass."""
    p = P.replace({"rope": {"mean_tension_time_s": 0.02, "permanent_strain_at_mbs": 0.02}})
    pl = MujocoPlant(p, H, rope="sectioned", permanent_elongation=True)
    m, d = pl.model, pl.data
    qx = m.jnt_qposadr[m.joint("xw").id]
    pl.reset(np.zeros(3))
    tensions = []
    for k in range(4000):
        d.qpos[qx] = 1.0e-3 if k < 2000 else 6.0e-4
        d.qvel[:] = 0.0
        pl.measure(np.zeros(3))
        tensions.append(pl.rope_force_n())
        pl.advance(0.0, 0.0, 0.0)
    mean, hist, a = 0.0, 0.0, H / p.rope.mean_tension_time_s
    for t in tensions:
        mean += a * (t - mean)
        hist = max(hist, mean)
    l0 = pl.config[0]["rope"]["lu"].sum()
    eps = p.rope.permanent_strain_at_mbs * hist / p.rope.mbs_n
    assert eps * l0 > 1e-4  # a visible 0.1 mm
    k_l = P.device.rope_stiffness_n_per_m
    # The rope is now (1 + eps) L0 long; at x_w = 0.6 mm the linear law (EA / L_i of the
    # reference lengths) gives k_l (2 x_w - eps L0).
    expect = k_l * (2 * 6.0e-4 - eps * l0)
    assert tensions[-1] == pytest.approx(expect, rel=1e-3)
    assert tensions[-1] < k_l * 2 * 6.0e-4  # and the force dropped


def test_sectioned_only_switches_need_the_sectioned_rope():
    with pytest.raises(ScenarioError, match="--pulley-inertia apply to the sectioned rope only"):
        MujocoPlant(P, H, pulley_inertia=True)
    with pytest.raises(ScenarioError, match="needs --pulley-inertia"):
        MujocoPlant(P, H, rope="sectioned", length_stiffness=True)
    with pytest.raises(ScenarioError, match="rope must be one of tendon, sectioned"):
        MujocoPlant(P, H, rope="flex")


def test_pulley_too_light_for_the_step_is_refused():
    p = P.replace({"rope": {"pulley_density_kg_m3": 20.0}})
    with pytest.raises(ScenarioError, match=r"rope.pulley_density_kg_m3 >= "):
        MujocoPlant(p, H, rope="sectioned", pulley_inertia=True)


@pytest.mark.parametrize(
    "values,needle",
    [
        ({"pulley_density_kg_m3": 0.0}, "rope.pulley_density_kg_m3 must be > 0"),
        ({"bearing_friction_nm": -0.1}, "rope.bearing_friction_nm must be > 0"),
        ({"bearing_viscous_nms": 0.0}, "rope.bearing_viscous_nms must be > 0"),
        ({"mbs_n": -5.0}, "rope.mbs_n must be > 0"),
        ({"fibre_beta_per_pct": -0.2}, "valid: alpha > 0 and alpha + 100 beta > 0"),
        ({"fibre_alpha": -1.0}, "rope.fibre_alpha must be > 0"),
        ({"capstan_mu": 2.5}, "rope.capstan_mu must be in [0, 2]"),
        ({"capstan_mu": -0.1}, "rope.capstan_mu must be >= 0"),
    ],
)
def test_bad_rope_parameters_name_the_field(values, needle):
    with pytest.raises(ParameterError) as exc:
        P.replace({"rope": values})
    assert needle in str(exc.value)


def test_cli_bad_rope_input_exits_2_before_simulating(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[rope]\nfibre_beta_per_pct = -0.5\n")
    r = run_bws("simulate", "--plant", "mujoco", "--rope", "sectioned", "--rope-law", "fibre",
                "--duration", "0.01", "--params", str(f), "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert "rope.fibre_alpha" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()
    r = run_bws("simulate", "--plant", "mujoco", "--pulley-inertia", "--duration", "0.01",
                "--out", str(tmp_path / "o2"))
    assert r.returncode == 2 and "--rope sectioned" in r.stderr and "Traceback" not in r.stderr


def test_mjcf_readme_names_every_sectioned_rope_element():
    """The sectioned-rope table (docs/rope_model.md) names exactly what the sectioned rope adds."""
    from pathlib import Path

    doc = Path(__file__).resolve().parents[1] / "docs" / "rope_model.md"
    text = doc.read_text(encoding="utf-8")
    kinds = {"site": mujoco.mjtObj.mjOBJ_SITE, "tendon": mujoco.mjtObj.mjOBJ_TENDON,
             "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR, "body": mujoco.mjtObj.mjOBJ_BODY,
             "joint": mujoco.mjtObj.mjOBJ_JOINT, "geom": mujoco.mjtObj.mjOBJ_GEOM}
    counts = {"site": "nsite", "tendon": "ntendon", "actuator": "nu", "body": "nbody",
              "joint": "njnt", "geom": "ngeom"}
    table = text.split("| sectioned-rope element | name | what it models |")[1].split("\n\n")[0]
    documented = set()
    for line in table.splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        documented |= {(cells[0], n.strip("` ")) for n in cells[1].split(",")}

    def names(m):
        return {(k, mujoco.mj_id2name(m, obj, i)) for k, obj in kinds.items()
                for i in range(getattr(m, counts[k])) if mujoco.mj_id2name(m, obj, i)}

    base = build_model(P, scene=True)
    sect = build_model(P, scene=True, options=ModelOptions(rope="sectioned", pulley_inertia=True,
                                                           bearing_friction=True))
    assert names(sect) - names(base) == documented


def test_validate_rope_effect_rows(tmp_path):
    """bws validate --rope-effects: one row per rope effect, none of the baseline rows again."""
    from analysis.validate import ROPE_EFFECTS_STUDY, effects_study
    from analysis.validate.common import mujoco_factory
    from bws_mj.runner import RunStore

    g = load_params("rate_2khz")
    rows = effects_study(g, mujoco_factory, quick=True, rate_hz=2000.0, label="2 kHz",
                         controllers=("model-based",), store=RunStore(tmp_path, mcap=False),
                         studies=ROPE_EFFECTS_STUDY)
    assert [r["effect"] for r in rows] == list(ROPE_EFFECTS_STUDY)
    fibre = rows[list(ROPE_EFFECTS_STUDY).index("fibre-rope law")]
    assert fibre["mujoco"]["stable"] and abs(fibre["change_max_force_error_N"]) < 1.0
