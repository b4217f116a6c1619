"""Returns the one check of a gain set's design and the one choice of a run's control rate.

A run of a controller the gains were not designed for is refused (exit 2) unless forced
(:func:`check_design`); a rate where the sampled loop is unstable too (:func:`check_rate`);
:func:`resolve_control_rate` says which rate a run uses and why (:class:`RunDesign`, which
the run's metrics record). :func:`resolve_run` makes the parameters, scenario and design of
a run from its named options, for the command line (bws_mj.commands) and a campaign's
points (bws_mj.sweep) alike.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bws_mj import stability as st
from bws_mj.errors import ParameterError, ScenarioError
from bws_mj.interrupts import signals_held
from bws_mj.loop import default_rate_hz
from bws_mj.params import ParamSet, load_params
from bws_mj.scenarios import Scenario
from controllers.registry import controller_class, names


def resolve_run(params_arg: str | Path | None, *, controller: str, plant: str,
                reference: str, compensation: str, duration_s: float,
                control_rate_hz: float | None, force: bool = False,
                adaptation: str | None = None, rope_preset: str | None = None,
                overrides: Mapping[str, Mapping[str, Any]] | None = None,
                run_unstable: bool = False) -> tuple[ParamSet, Scenario, RunDesign]:
    """Returns the parameters, scenario and design of a run (errors exit 2).

    ``params_arg`` names the parameters (``--params``: a TOML file or a shipped gain set;
    None: Table 1). ``overrides`` ({section: {field: value}}, a campaign point's) apply on
    top of them as :meth:`ParamSet.replace` applies them, before the design is checked;
    ``adaptation`` sets the adaptive law, ``rope_preset`` the sectioned rope's make.
    ``run_unstable`` runs a ``control_rate_hz`` where the sampled loop is unstable (a
    campaign over rates asks where the loop diverges), recorded as design_overridden.
    """
    params = load_params(params_arg)
    if overrides:
        params = params.replace(overrides)
    if adaptation is not None:
        check_adaptive(controller, "--adaptation")
        # the design (gains, rate) stays: the law changes no frozen margin
        params = params.replace({"adaptation": {"law": adaptation},
                                 "design": params.to_dict()["design"]})
    if rope_preset is not None:
        if plant != "mujoco" and rope_preset != "table1":
            raise ScenarioError(
                f"--rope-preset {rope_preset} applies to --plant mujoco --rope sectioned only; "
                f"the {plant} plant's rope is Table 1's k_l; valid: add --plant mujoco --rope "
                "sectioned, or drop it"
            )
        params = params.replace({"rope": {"preset": rope_preset}})
    scenario = Scenario(reference, compensation, duration_s)
    design = design_for_run(
        params, (controller,), name=params_label(params_arg),
        control_rate_hz=control_rate_hz, force=force, force_rate=run_unstable,
    )
    return params, scenario, design


#: Why a run uses the rate it uses (metrics "control_rate_source").
RATE_FROM_OPTION = "given (--control-rate)"
RATE_FROM_DESIGN = "the design rate of {name} ([design] control_rate_hz)"
RATE_COMPUTED = (
    "computed from the gains ({name} states no design rate): a round rate >= 2x the minimum "
    "stable one (bws_mj.stability.default_control_rate_hz)"
)


@dataclass(frozen=True)
class RunDesign:
    """Returns the control rate [Hz] a command runs at, why, and whether --force overrode
    the gains' design (the controller is not one they were designed for)."""

    control_rate_hz: float
    control_rate_source: str
    design_overridden: bool = False

    def metrics(self) -> dict[str, Any]:
        """Returns the entries a run's metrics (or a report) records about its design."""
        return {"control_rate_source": self.control_rate_source,
                "design_overridden": self.design_overridden}


def params_label(params_arg: str | Path | None) -> str:
    """Returns how messages name the parameters of --params (a gain set name or a file)."""
    return "the Table 1 parameters" if params_arg is None else f"gain set {str(params_arg)!r}"


def check_adaptive(controller: str, option: str) -> None:
    """Refuses (exit 2) ``option`` for a controller that does not adapt (it would be ignored,
    and the run would record a law it never ran)."""
    if controller_class(controller).adaptive:
        return
    adaptive = [n for n in names() if controller_class(n).adaptive]
    raise ScenarioError(
        f"{option} sets the law of an adaptive controller; --controller {controller} does not "
        f"adapt, so it would be ignored; valid: --controller {' or '.join(adaptive)}, or drop "
        f"{option}"
    )


def known_controllers() -> tuple[str, ...]:
    """Returns the names of the registered controllers (controllers.registry)."""
    return tuple(names())


def check_design(params: ParamSet, controllers: Sequence[str], *, name: str,
                 force: bool = False) -> bool:
    """Returns True where ``force`` runs a controller the gains were not designed for.

    Raises ParameterError (exit 2) when design.controllers names an unknown controller, or,
    without ``force``, when one of ``controllers`` is not in it (an empty list allows any).
    The message names the parameters (``name``), their design controllers and rate, and
    --force.
    """
    design = params.design
    known = known_controllers()
    unknown = [c for c in design.controllers if c not in known]
    if unknown:
        raise ParameterError(
            f"{name}: [design] controller names {', '.join(unknown)}, not a controller; "
            f"valid: {', '.join(known)}"
        )
    outside = [c for c in controllers if not design.allows(c)]
    if not outside:
        return False
    if force:
        return True
    rate = (f"{design.control_rate_hz:g} Hz" if design.control_rate_hz > 0
            else "a rate computed from the gains")
    raise ParameterError(
        f"{name} was designed for --controller {' or '.join(design.controllers)} at {rate} "
        f"([design] of --params), not for {' or '.join(outside)}; use --controller "
        f"{design.controllers[0]}, or pass --force to run it anyway (the run records "
        f"design_overridden: true)"
    )


def resolve_control_rate(params: ParamSet, controller: str, control_rate_hz: float | None, *,
                         name: str) -> tuple[float, str]:
    """Returns the control rate [Hz] of a run and why: the given one, else the default of
    :func:`bws_mj.loop.default_rate_hz` (the design rate, or one computed from the gains)."""
    if control_rate_hz is not None:
        return float(control_rate_hz), RATE_FROM_OPTION
    source = RATE_FROM_DESIGN if params.design.control_rate_hz > 0 else RATE_COMPUTED
    return float(default_rate_hz(params, controller)), source.format(name=name)


def design_for_run(params: ParamSet, controllers: Sequence[str], *, name: str,
                   control_rate_hz: float | None, force: bool = False,
                   check_stable: bool = True, force_rate: bool = False) -> RunDesign:
    """Returns the :class:`RunDesign` of a run of ``controllers`` (the first sets the
    computed rate) after :func:`check_design` and, for a rate given or the design's own,
    :func:`check_rate`
    (unless ``check_stable`` is False: ``bws stability`` reports unstable rates; ``force_rate``
    runs an unstable rate, recorded, without ``force`` for the design); errors exit 2."""
    overridden = check_design(params, controllers, name=name, force=force)
    if control_rate_hz is not None:
        params.limits.check_control_rate(control_rate_hz)
    elif params.design.control_rate_hz > 0:
        params.limits.check_control_rate(params.design.control_rate_hz,
                                         f"{name}: [design] control_rate_hz")
    rate, source = resolve_control_rate(params, controllers[0], control_rate_hz, name=name)
    # The design's own rate is checked too: a [design] table may name a rate (or a
    # controller) its gains are not stable at; a computed rate is stable by construction.
    # A campaign point (force_rate) runs the design rate whatever it is: not analysed there.
    at_design = params.design.control_rate_hz > 0 and not force_rate
    if check_stable and (control_rate_hz is not None or at_design):
        # Held off while the analysis runs: numba's compiler calls back into Python through
        # ctypes, where a KeyboardInterrupt would print as a traceback and be dropped.
        with signals_held():
            overridden = check_rate(params, controllers, rate, name=name,
                                    force=force or force_rate,
                                    what=("--control-rate" if control_rate_hz is not None
                                          else "[design] control_rate_hz")) or overridden
    return RunDesign(rate, source, overridden)


def check_rate(params: ParamSet, controllers: Sequence[str], rate_hz: float, *, name: str,
               force: bool = False, what: str = "--control-rate") -> bool:
    """Returns True where ``force`` runs a controller at a rate where its sampled loop is
    unstable (bws_mj.stability, the adaptive laws with their estimates frozen at a_hat(0));
    without ``force`` that is an error (exit 2) naming the minimum stable rate."""
    for c in controllers:
        if c not in st.ANALYSABLE or st.spectral_radius(params, c, rate_hz) < 1.0:
            continue
        if force:
            return True
        try:
            need = f"at least {st.minimum_stable_rate_hz(params, c):.6g} Hz"
        except Exception:  # noqa: BLE001 - no stable rate in the searched range
            lo, hi = st.RATE_SEARCH_HZ
            need = f"a rate in {lo:g}..{hi:g} Hz: none is stable"
        fix = ("" if what == "--control-rate" else
               "; the [design] table of the parameters does not hold for these gains: give "
               "a stable --control-rate or correct [design]")
        raise ParameterError(
            f"{name}: --controller {c} at {what} {rate_hz:g} Hz is unstable (sampled "
            f"loop, bws stability); it needs {need}{fix}; pass --force to run it anyway (the run "
            f"records design_overridden: true)"
        )
    return False
