"""bws validate: checks computed from the runs; a model broken on purpose fails them."""

from __future__ import annotations

import json
import math

import pytest

from analysis import validate as v
from bws_mj.params import ParamSet
from bws_mj.runner import RunStore
from bws_mj.runspec import RunSpec
from tests.conftest import run_bws


def test_check_passes_only_on_a_finite_value_within_tolerance():
    assert v.Check("a", "m", 0.5, 1.0, "s").passed
    assert not v.Check("a", "m", 1.5, 1.0, "s").passed
    assert not v.Check("a", "m", math.nan, 1.0, "s").passed
    assert not v.Check("a", "m", None, 1.0, "s").passed


def test_closed_loop_agreement_fails_for_a_broken_mujoco_model():
    params = ParamSet()
    broken = params.replace({"device": {"spring_stiffness_n_per_m": 1.5 * 96800.0}})
    only = [("constant", "model-based", "full")]
    good, _, _ = v.closed_loop(params, params, v.mujoco_factory, v.LUMPED_ASSUMPTIONS, quick=True,
                               rate_hz=None, store=RunStore(None), only=only)
    bad, _, _ = v.closed_loop(params, broken, v.mujoco_factory, v.LUMPED_ASSUMPTIONS, quick=True,
                              rate_hz=None, store=RunStore(None), only=only)
    assert all(c.passed for c in good), [c for c in good if not c.passed]
    by_name = {c.metric: c for c in bad}
    # The force loop hides a 50 % spring error in the rope force (feedback), not in the
    # motor angle it needs to get there.
    assert not by_name["rms_angle_difference_over_range"].passed
    assert by_name["rms_angle_difference_over_range"].value > 3 * params.validation.angle_rms_fraction


def test_frequency_response_check_fails_for_a_broken_model():
    params = ParamSet()
    broken = params.replace({"device": {"trolley2_mass_kg": 14.0}})  # moves the 99.4 Hz resonance
    checks, _ = v.open_loop(params, broken, v.lumped_factory, {}, quick=True)
    by_name = {c.name: c for c in checks}
    assert not by_name["frequency response: magnitude"].passed
    # The lumped transfer function itself: static gain 1/(2r) N per N m.
    h0 = abs(v.transfer_torque_to_force(params, [1e-4])[0])
    assert h0 == pytest.approx(1 / (2 * params.device.r_m_per_rad), rel=1e-3)


def test_validate_quick_end_to_end(tmp_path):
    out = tmp_path / "val"
    r = run_bws("validate", "--quick", "--out", str(out), timeout=600)
    report = json.loads((out / "report.json").read_text())
    assert report["n_checks"] == len(report["checks"]) > 30
    for c in report["checks"]:
        assert set(c) >= {"name", "metric", "value", "tolerance", "passed", "scenario"}
    assert r.returncode == (0 if report["passed"] else 1), r.stderr
    assert report["passed"], [c for c in report["checks"] if not c["passed"]]
    for name in report["figures"]:
        assert (out / name).stat().st_size > 10_000
    assert {e["name"] for e in report["envelopes"]} == set(v.ENVELOPES)
    effects = {row["effect"] for row in report["effects"]}
    assert set(v.EFFECTS_STUDY) <= effects
    md = (out / "report.md").read_text()
    assert "Where the lumped model breaks" in md and "Validity envelope" in md


def test_euler_lumped_plant_converges_to_the_exact_one():
    import numpy as np

    params = ParamSet()
    dev = params.device
    zp = np.zeros(3)
    forces = []
    for plant in (v.EulerLumpedPlant(dev, 1e-5), v.lumped_factory(params, 1e-5)):
        plant.reset(zp)
        for _ in range(2000):  # 20 ms under a 0.3 N m step: through the 99 Hz rope mode
            plant.advance(0.3, 0.0, 0.0)
        forces.append(plant.measure(zp)[2])
    assert forces[0] == pytest.approx(forces[1], rel=0.02)
    assert forces[0] != forces[1]  # a different scheme, not the same code


def test_run_store_numbers_named_runs_and_saves_nothing_without_root(tmp_path):
    from bws_mj.scenarios import Scenario

    params = ParamSet()
    sc = Scenario("constant", "full", 0.01)
    store = RunStore(tmp_path / "runs", mcap=False)
    a = store.run(RunSpec.of(params, sc, "model-based", control_rate_hz=1e4), name="first (a/b)")
    store.run(RunSpec.of(params, sc, "model-based", control_rate_hz=1e4))  # no name: not saved
    store.run(RunSpec.of(params, sc, "model-based", control_rate_hz=1e4), name="second")
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["001_first__a_b_", "002_second"]
    saved = json.loads((tmp_path / "runs" / "001_first__a_b_" / "metrics.json").read_text())
    assert saved["max_force_error_N"] == a.metrics["max_force_error_N"]
    assert not (tmp_path / "runs" / "002_second" / "run.mcap").exists()
    unsaved = RunStore(None)
    unsaved.run(RunSpec.of(params, sc, "model-based", control_rate_hz=1e4), name="ignored")
    assert unsaved.count == 0 and store.count == 2


def test_dwell_frequencies_pass_through_the_passive_resonance():
    from analysis.validate.open_loop import dwell_frequencies_hz

    params = ParamSet()
    f_res = params.device.passive_frequency_hz()
    for quick in (True, False):
        freqs = dwell_frequencies_hz(params, quick=quick)
        assert min(abs(freqs - f_res)) <= 0.05  # dwelt at to 0.1 Hz


def _saved(root):
    """Returns each saved run's folder name and metrics (without its run id and wall times)."""
    out = {}
    for d in sorted(root.iterdir()):
        m = json.loads((d / "metrics.json").read_text())
        out[d.name] = {k: x for k, x in m.items() if k != "run_id" and "wall" not in k}
    return out


def test_studies_on_a_two_worker_local_cluster_equal_the_serial_ones(tmp_path):
    """The runs of the closed-loop grid and an envelope, made on Dask (as `bws validate`
    makes them), give the same numbers, folders and checks as made one after another."""
    from bws_mj.sweep.tasks import TaskExecutor

    params = ParamSet()
    only = [("constant", "model-based", "full"), ("sigmoid", "adaptive", "partial")]
    prac = v.practical_params()

    def studies(store):
        cl = v.closed_loop(params, params, v.mujoco_factory, v.LUMPED_ASSUMPTIONS, quick=True,
                           rate_hz=None, store=store, only=only)
        env = v.envelope(prac, v.mujoco_factory, quick=True, rate_hz=2000.0,
                         effects=v.ENVELOPES["kinematic torso"], name="kinematic torso",
                         store=store)
        checks, infos, _ = cl
        return [c.__dict__ for c in checks], infos, env

    serial = studies(RunStore(tmp_path / "serial", mcap=False))
    with TaskExecutor(workers=2, progress=False) as ex:
        parallel = studies(RunStore(tmp_path / "dask", mcap=False, executor=ex))
    assert parallel == serial
    assert _saved(tmp_path / "dask") == _saved(tmp_path / "serial")
    assert len(list((tmp_path / "dask").iterdir())) == 4 + 12


def test_a_signal_stops_the_study_executor_with_every_run_folder_whole(tmp_path):
    import os
    import signal

    from bws_mj.rundir import verify_manifest
    from bws_mj.scenarios import Scenario
    from bws_mj.sweep.tasks import TaskExecutor

    params = ParamSet()
    sc = Scenario("constant", "full", 0.5)
    root = tmp_path / "runs"
    with pytest.raises(KeyboardInterrupt), TaskExecutor(workers=2, progress=False) as ex:
        store = RunStore(root, mcap=False, executor=ex)
        handles = [store.submit(
            RunSpec.of(params, sc, "model-based", control_rate_hz=2e4),
            name=f"r{i}",
        )
                   for i in range(8)]
        os.kill(os.getpid(), signal.SIGINT)  # only recorded: no new run starts
        for h in handles:
            h.result()
    saved = sorted(root.iterdir())
    # The runs on the cluster (one per worker) finished whole; none after them started.
    assert [d.name for d in saved] == ["001_r0", "002_r1"][: len(saved)]
    for d in saved:
        assert d.name[:3].isdigit() and not verify_manifest(d), d  # whole, never .partial


def test_open_loop_split_into_tasks_on_two_workers_equals_the_serial_study():
    """The open-loop study goes to the executor as one task per run (torque step, each
    sine-dwell frequency, torso with the motor held), and gives the same checks and series,
    bit for bit, as made here one after another."""
    from analysis.validate.open_loop import dwell_frequencies_hz, submit_open_loop
    from bws_mj.sweep.tasks import TaskExecutor

    params = ParamSet()
    serial = v.open_loop(params, params, v.mujoco_factory, {}, quick=True)

    class Counting:
        def __init__(self, ex):
            self.ex, self.tasks = ex, []

        def submit(self, fn, *args, **kwargs):
            self.tasks.append(fn.__name__)
            return self.ex.submit(fn, *args, **kwargs)

    with TaskExecutor(workers=2, progress=False) as ex:
        counting = Counting(ex)
        parallel = submit_open_loop(RunStore(None, executor=counting), params, params,
                                    v.mujoco_factory, {}, quick=True).result()
    n_freqs = len(dwell_frequencies_hz(params, quick=True))
    assert counting.tasks == ["_torque_step"] + ["_dwell"] * n_freqs + ["_torso_motor_held"]
    checks_s, info_s = serial
    checks_p, info_p = parallel
    assert [c.__dict__ for c in checks_p] == [c.__dict__ for c in checks_s]
    assert json.dumps(info_p) == json.dumps(info_s)
    assert [c.name for c in checks_s] == [
        "torque step: rope force RMS difference", "frequency response: magnitude",
        "frequency response: phase", "torso motion, motor held: rope force RMS difference"]
