"""The sections only the MuJoCo model has: the multibody mechanism and the sectioned rope."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from bws_mj.errors import ParameterError
from bws_mj.params.fields import FINITE, NONNEGATIVE, _f, _floats, _validate
from bws_mj.params.ropes import PRESET_FIELDS, REAL_ROPES, ROPE_PRESETS, real_rope_rows

#: The pulley shapes of rope.pulley_shape.
PULLEY_SHAPES = ("solid", "sheave")


@dataclass(frozen=True)
class MultibodyParams:
    """Returns the parameters only the MuJoCo model has (each assumed, with its reason)."""

    trolley1_mass_kg: float = _f(
        2.0,
        "kg",
        "assumed: a ball-screw nut carriage; J_rotor = I_Z - m_1 r^2 keeps the reduced inertia I_Z",
    )
    timestep_s: float = _f(
        0.0,
        "s",
        "physics step of the MuJoCo plant, a whole fraction of the control period; 0 means "
        "automatic: the fewest whole substeps per period with a step <= max_timestep_s "
        "(one step per period at the Table 1 rate of 500 kHz)",
        NONNEGATIVE,
    )
    max_timestep_s: float = _f(
        5.0e-5,
        "s",
        "numerical choice (issue 3): MuJoCo's semi-implicit Euler matches the exact lumped ZOH "
        "within 0.12 N RMS of rope force for the 1, 2 and 5 kHz gain sets at h <= 50 us; at "
        "h = 100 us the 1 kHz set diverges from it (rope goes slack), at 250-500 us the 2 kHz set",
    )
    screw_friction_nm: float = _f(
        0.02,
        "N m",
        "assumed: drag torque of a preloaded ball screw of this size (catalogue order 0.01-0.05 N m); "
        "Coulomb friction on the rotor, only with the friction effect",
        NONNEGATIVE,
    )
    rail_friction_n: float = _f(
        2.0,
        "N",
        "assumed: Coulomb friction of a linear-guide carriage (mu ~ 0.005 plus seal drag), per "
        "trolley, only with the friction effect",
        NONNEGATIVE,
    )
    rope_damping_ns_per_m: float = _f(
        100.0,
        "N s/m",
        "assumed: polyester rope, about 3 % damping of the 99 Hz trolley-2 mode (4 b_l / (2 m_w w)); "
        "acts only while the rope is taut, only with the rope-damping effect",
        NONNEGATIVE,
    )
    servo_torque_limit_nm: float = _f(
        3.8,
        "N m",
        "assumed: peak torque of a 400 W AC servo (1.27 N m rated, 3x peak); the paper gives none; "
        "only with the torque-limit effect",
    )
    force_noise_std_n: float = _f(
        0.5,
        "N",
        "assumed: load-cell noise, 0.1 % of a 500 N range; Gaussian, seeded; only with the "
        "force-noise effect",
        NONNEGATIVE,
    )
    force_quantum_n: float = _f(
        0.12,
        "N",
        "assumed: one count of a 12-bit converter over 500 N; only with the force-quantization effect",
    )
    torso_mass_kg: float = _f(
        75.0,
        "kg",
        "assumed: adult patient body mass (300 N then unloads 41 %); compliant patient only",
    )
    leg_stiffness_n_per_m: float = _f(
        20000.0,
        "N/m",
        "assumed: vertical leg stiffness in walking, order 10-30 kN/m; compliant patient only",
    )
    leg_damping_ns_per_m: float = _f(
        600.0,
        "N s/m",
        "assumed: about 0.25 of critical damping of torso mass on the legs; compliant patient only",
        NONNEGATIVE,
    )
    fall_at_s: float = _f(
        3.0, "s", "assumed: when the legs give way in the fall scenario (--fall, bws safety)", NONNEGATIVE
    )
    fall_duration_s: float = _f(0.2, "s", "assumed: how long the legs take to give way (a knee buckling)")
    fall_leg_force_fraction: float = _f(
        0.0, "-", "assumed: share of the gait's leg force left after the fall (0: the legs carry nothing)",
        NONNEGATIVE,
    )
    gravity_m_per_s2: float = _f(
        9.81, "m/s^2",
        "standard gravity (mjcf/bws.xml's <option gravity>, which the model's option takes from "
        "here); the fall-arrest supervisor's patient weight m g uses it too",
    )
    torso_com_below_m: float = _f(
        0.35, "m",
        "assumed: the compliant torso's centre of mass this far below its body origin (the "
        "harness); a slide joint's dynamics do not depend on it",
        NONNEGATIVE,
    )
    torso_inertia_kgm2: tuple[float, float, float] = _floats(
        (5.0, 5.0, 1.0), "kg m^2",
        "assumed: a trunk-sized principal inertia of the compliant torso (irrelevant for a "
        "slide joint, but MuJoCo needs a valid one)",
    )
    screw_solref: tuple[float, float] = _floats(
        (0.002, 1.0), "s, -",
        "ball-screw equality's time constant and damping ratio (docs/mujoco_notes.md section 1: "
        "0.07 um of constraint violation)",
    )
    screw_solimp: tuple[float, float, float, float, float] = _floats(
        (0.9999, 0.9999, 0.001, 0.5, 2.0), "-, -, m, -, -",
        "ball-screw equality's impedance d0, dwidth, width, midpoint, power "
        "(docs/mujoco_notes.md section 1)",
    )
    bearing_solref: tuple[float, float] = _floats(
        (1.0e-4, 1.0), "s, -",
        "friction-loss constraint of a pulley bearing: time constant (MuJoCo clamps it to two "
        "physics steps) and damping ratio; with the default 0.02 s a pulley turning at 0.05 "
        "rad/s carried 0.145 of its friction torque (docs/rope_model.md, bearing friction)",
    )
    bearing_solimp: tuple[float, float, float, float, float] = _floats(
        (0.99, 0.999, 0.001, 0.5, 2.0), "-, -, m, -, -",
        "friction-loss constraint of a pulley bearing: impedance d0, dwidth, width, midpoint, "
        "power (docs/rope_model.md, bearing friction)",
    )

    def __post_init__(self) -> None:
        _validate(self, "multibody")
        if self.fall_leg_force_fraction > 1.0:
            raise ParameterError(
                f"multibody.fall_leg_force_fraction must be in [0, 1], got {self.fall_leg_force_fraction!r}"
            )


@dataclass(frozen=True)
class RopeParams:
    """Returns the parameters of the MuJoCo plant's sectioned rope (``--rope sectioned``,
    issue 16): pulley material, bearing friction and the fibre-rope law.

    The rope's axial stiffness EA is not a field: it is k_l L0 (``device.rope_stiffness_n_per_m``
    times the compiled rope length), so that with every rope effect off the sectioned rope
    is the Table 1 rope. Pulley sizes come from the layout (``mjcf/bws.xml``).
    """

    pulley_density_kg_m3: float = _f(
        2700.0, "kg/m^3",
        "aluminium alloy (handbook density of 6061/6082, 2.70 g/cm^3); with pulley_shape solid "
        "each pulley a solid disc of the layout's radius and width: I = m r^2 / 2 (40 mm x 24 mm: "
        "0.326 kg, 2.6e-4 kg m^2, the upper bound); with sheave its rings (pulley_mass_inertia)",
    )
    bearing_friction_nm: float = _f(
        0.005, "N m",
        "assumed: Coulomb torque of a pulley's ball bearings, SKF's simplified model M = 0.5 mu P d "
        "with mu = 0.0015 (deep-groove ball bearing), P ~ 600 N (twice the set force), bore "
        "d = 10 mm: 4.5e-3 N m; only with the bearing-friction effect",
    )
    bearing_viscous_nms: float = _f(
        1.0e-5, "N m s/rad",
        "assumed: viscous drag of a greased, sealed pulley bearing (2.5e-5 N m at the 2.5 rad/s "
        "a 40 mm pulley turns at 0.1 m/s of rope); only with the bearing-friction effect",
    )
    capstan_mu: float = _f(
        0.15, "-",
        "assumed: friction coefficient of a polyester rope in an aluminium pulley groove (dry "
        "textile on metal, order 0.1-0.2); slip when T_high / T_low > exp(mu theta), theta the "
        "wrap angle (pi on the moving pulley, pi/2 on the fixed one); only with capstan slip",
        NONNEGATIVE,
    )
    fibre_alpha: float = _f(
        11.6, "-",
        "Syrope / DNV form of a polyester rope's dynamic stiffness K_rd = EA_dyn / MBS = "
        "alpha + beta T_mean[% MBS]: intercept from NREL MoorPy's line-property library "
        "(moorpy/library/MoorProps_default.yaml, lineProps.polyester.EAd_MBL = 11.6, a public "
        "dataset for polyester mooring ropes; the primary Syrope / DNV-RP-E305 test data were "
        "not reachable here); dimensionless, so it is taken over to the BWS rope unchanged",
    )
    fibre_beta_per_pct: float = _f(
        0.40, "1/%MBS",
        "slope beta of the same law (A = alpha MBS [N], B = 100 beta [-] in K_dyn = A + B T_mean): "
        "MoorPy's lineProps.polyester.EAd_MBL_Lm = 40.0 per fraction of MBS (0.40 per %MBS), "
        "same file; may be negative while K stays > 0 up to MBS",
        FINITE,
    )
    mbs_n: float = _f(
        2.1263e5, "N",
        "preset table1: scaled, not a catalogue value: the minimum breaking strength that makes "
        "the fibre law's EA_dyn at the 300 N set force (reference.constant_force_n) equal the "
        "Table 1 rope, k_l L0 = 2.4785e6 N (alpha MBS + 100 beta 300 N), so that its fibre law "
        "changes EA by only 0.49 % at 300 N; a real 6 mm polyester rope (MoorPy MBL_d2 = 308e6 "
        "N/m^2: 11.1 kN, preset polyester-6mm) has EA_dyn = 1.41e5 N, 17.6x softer; other "
        "presets: the rope's real MBS (bws_mj/params/ropes.py)",
    )
    mean_tension_time_s: float = _f(
        5.0, "s",
        "assumed: time constant of the running mean tension T_mean of the fibre law (five "
        "gait cycles of 1 s), a first-order low-pass of each section's tension",
    )
    permanent_strain_at_mbs: float = _f(
        0.08, "-",
        "assumed: permanent (construction + polymer) strain eps_p = this x T_max_mean / MBS, "
        "T_max_mean the highest mean tension seen; the order of the working strain a bedded-in "
        "polyester rope shows (Flory and Ahjem's change-in-length properties: a few % at 20-30 % "
        "MBS); only with the permanent-elongation effect",
        NONNEGATIVE,
    )

    diameter_m: float = _f(
        0.006, "m",
        "preset table1: assumed, a 6 mm braided polyester rope, the size a BWS of this force "
        "needs (MBS of 6 mm polyester 11.1 kN by MoorPy's MBL_d2, 37 x the 300 N set force); "
        "with rope mass only: linear density rho_fibre pi d^2 / 4 x fill_factor; in the sheave's "
        "groove (pulley_shape = sheave)",
    )
    fibre_density_kg_m3: float = _f(
        1380.0, "kg/m^3",
        "polyester (PET) fibre density, specific gravity 1.38 (MoorPy's "
        "lineProps.polyester.density, moorpy/library/MoorProps_default.yaml); with rope mass only",
    )
    fill_factor: float = _f(
        0.6265, "-",
        "fraction of the rope's circular cross-section that is fibre: MoorPy's polyester "
        "mass_d2 = 679 kg/m/m^2 over 1380 kg/m^3 x pi / 4 (same file): 0.0244 kg/m at 6 mm; "
        "with rope mass only",
    )
    mass_segments: float = _f(
        4.0, "-",
        "numerical choice: segments of each rope section with rope mass (N - 1 lumped masses "
        "between them, a whole number 2..16); halving the segments (4 -> 8) changes the "
        "closed-loop maximum force error by < 1 % (0.003-0.04 %; tests/test_rope_mass.py)",
    )
    node_step_s: float = _f(
        25e-6, "s",
        "numerical choice: longest backward-Euler step of the rope's nodes with rope damping "
        "(at least 2 per physics step); against the explicit scheme resolved in time the "
        "closed-loop maximum force error differs by 0.085-0.12 % at two steps per physics step "
        "(docs/rope_model.md, \"Rope mass\")",
    )

    preset: str = field(
        default="table1",
        metadata={
            "unit": "-", "choices": ROPE_PRESETS,
            "source": "which rope (bws_mj/params/ropes.py, docs/guide/ropes.md): table1 is the "
            "paper's rope (EA = k_l L0, the MBS scaled to it); polyester-6mm/8mm/10mm and "
            "hmpe-6mm/8mm are ropes that exist, from NREL MoorPy's published line properties; "
            "setting it in a [rope] table sets every field the rope decides, then that table's "
            "other keys apply",
        },
    )
    axial_stiffness_n: float = _f(
        0.0, "N",
        "EA of the sectioned rope's linear law; 0 (preset table1): k_l L0, the Table 1 rope; a "
        "real preset: its dynamic EA at the 300 N set force (alpha MBS + beta 300 N)",
        NONNEGATIVE,
    )
    static_axial_stiffness_n: float = _f(
        0.0, "N",
        "quasi-static EA = EA_MBL x MBS a slow pull measures (MoorPy lineProps EA_MBL); stated "
        "for comparison with an identified k_l, the plant uses the dynamic one; 0 (preset "
        "table1): not stated",
        NONNEGATIVE,
    )
    damping_ratio: float = _f(
        0.0, "-",
        "the rope's damping as a ratio of critical of the trolley-2 mode with the motor held, "
        "w = sqrt((k_s + 4 EA / L0) / m_w): a Kelvin-Voigt damping time tau_d in every section "
        "with 4 tau_d EA / L0 = 2 zeta m_w w (RopeParams.damping_time_s), only with the "
        "rope-damping effect; 0 (preset table1): multibody.rope_damping_ns_per_m",
        NONNEGATIVE,
    )
    pulley_shape: str = field(
        default="solid",
        metadata={
            "unit": "-", "choices": PULLEY_SHAPES,
            "source": "solid: each pulley a solid disc of the layout's radius and width (the "
            "upper bound of its inertia; preset table1); sheave: a grooved sheave with hub and "
            "web (sheave_* fields, groove of the rope's diameter), 0.5-0.8x the disc",
        },
    )
    sheave_bore_radius_m: float = _f(
        0.0095, "m",
        "radius of the sheave's bearing seat: a 6800 deep-groove ball bearing (10 mm bore, 19 mm "
        "outside diameter, the bearing of bearing_friction_nm); the bearing's outer ring is "
        "left out of the inertia",
    )
    sheave_hub_m: float = _f(
        0.002, "m", "assumed: radial thickness of the hub around the bearing seat (full width)",
    )
    sheave_rim_m: float = _f(
        0.0025, "m", "assumed: radial thickness of the rim under the groove's bottom (full width)",
    )
    sheave_web_width_m: float = _f(
        0.008, "m", "assumed: axial width of the web between hub and rim (1/3 of the 24 mm sheave)",
    )
    sheave_groove_width_factor: float = _f(
        1.1, "-",
        "groove width over the rope's diameter (a groove radius of 0.53-0.55 d, the usual "
        "sheave practice); the groove is as deep as the rope's diameter",
    )

    def pulley_mass_inertia(self, radius_m: float, half_width_m: float) -> tuple[float, float]:
        """Returns (mass [kg], axial inertia [kg m^2]) of a pulley of outer radius and half
        width [m] in rope.pulley_density_kg_m3: a solid disc (pulley_shape solid) or a sheave
        of rings (hub, web, rim less the groove; pulley_shape sheave), each ring's
        m (r_o^2 + r_i^2) / 2."""
        rho, r_out, w = self.pulley_density_kg_m3, float(radius_m), 2.0 * float(half_width_m)
        if self.pulley_shape == "solid":  # the arithmetic of the disc before sheaves existed
            m = rho * math.pi * r_out * r_out * 2.0 * float(half_width_m)
            return m, 0.5 * m * r_out * r_out
        d = self.diameter_m
        r_b = self.sheave_bore_radius_m
        r_hub = r_b + self.sheave_hub_m
        r_groove = r_out - d  # the groove's bottom
        r_rim = r_groove - self.sheave_rim_m
        gw = min(self.sheave_groove_width_factor * d, w)
        if not r_b < min(r_hub, r_rim) or r_groove <= r_b:
            raise ParameterError(
                f"rope.pulley_shape = 'sheave' does not fit a pulley of radius "
                f"{r_out * 1e3:.4g} mm: bore {r_b * 1e3:.4g} mm, groove {d * 1e3:.4g} mm deep, "
                f"rim {self.sheave_rim_m * 1e3:.4g} mm; valid: sheave_bore_radius_m + "
                "sheave_rim_m + diameter_m < radius, or pulley_shape = 'solid'"
            )
        rings = [(r_b, min(r_hub, r_rim), w)]  # hub (it meets the rim where there is no web)
        if r_rim > r_hub:
            rings.append((r_hub, r_rim, min(self.sheave_web_width_m, w)))  # web
        rings.append((max(r_rim, r_b), r_groove, w))  # rim under the groove
        rings.append((r_groove, r_out, w - gw))  # the flanks beside the groove
        m = i = 0.0
        for r_i, r_o, width in rings:
            mi = rho * math.pi * (r_o * r_o - r_i * r_i) * width
            m += mi
            i += 0.5 * mi * (r_o * r_o + r_i * r_i)
        return m, i

    def damping_time_s(self, ea_n: float, l0_m: float, dev: Any) -> float:
        """Returns the rope's Kelvin-Voigt damping time tau_d [s] (damping c = tau_d EA / L0)
        that gives the trolley-2 mode with the motor held, m_w x'' + 4 c x' + (k_s + 4 EA / L0) x
        = 0 of device ``dev``, the damping ratio ``damping_ratio``: 4 c = 2 zeta m_w w."""
        k_rope = ea_n / l0_m
        w = math.sqrt((dev.spring_stiffness_n_per_m + 4.0 * k_rope) / dev.trolley2_mass_kg)
        return 2.0 * self.damping_ratio * dev.trolley2_mass_kg * w / (4.0 * k_rope)

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> RopeParams:
        """Returns the rope of preset ``name`` with ``overrides`` applied (ParameterError for an
        unknown name or field)."""
        values = {**preset_values(name), "preset": name, **overrides}
        return cls(**values)

    def linear_density_kg_m(self) -> float:
        """Returns the rope's mass per length [kg/m]: rho_fibre pi d^2 / 4 x fill factor."""
        return self.fibre_density_kg_m3 * math.pi * self.diameter_m ** 2 / 4.0 * self.fill_factor

    def __post_init__(self) -> None:
        _validate(self, "rope")
        n = self.mass_segments
        if n != int(n) or not 2 <= n <= 16:
            raise ParameterError(f"rope.mass_segments must be a whole number in [2, 16], got {n!r}")
        if self.fill_factor > 1.0:
            raise ParameterError(f"rope.fill_factor must be in (0, 1], got {self.fill_factor!r}")
        if self.capstan_mu > 2.0:
            raise ParameterError(f"rope.capstan_mu must be in [0, 2], got {self.capstan_mu!r}")
        low = self.fibre_alpha + 100.0 * self.fibre_beta_per_pct  # K_rd at T_mean = MBS
        if self.fibre_alpha <= 0.0 or low <= 0.0:
            raise ParameterError(
                f"rope.fibre_alpha = {self.fibre_alpha!r} and rope.fibre_beta_per_pct = "
                f"{self.fibre_beta_per_pct!r} give a fibre-law stiffness K_rd = alpha + beta T[%MBS] "
                f"of {min(self.fibre_alpha, low):.4g} <= 0 over the operating tensions 0..MBS; "
                "valid: alpha > 0 and alpha + 100 beta > 0"
            )

    def fibre_ab(self) -> tuple[float, float]:
        """Returns (A [N], B [-]) of K_dyn = EA_dyn = A + B T_mean."""
        return self.fibre_alpha * self.mbs_n, 100.0 * self.fibre_beta_per_pct




def preset_rows(name: str) -> dict[str, tuple[Any, str]]:
    """Returns {field: (value, source)} of rope preset ``name``: table1 is RopeParams'
    defaults, the others :func:`bws_mj.params.ropes.real_rope_rows` (a ParameterError names
    the valid presets for any other name)."""
    if name == "table1":
        fields = RopeParams.__dataclass_fields__
        return {n: (fields[n].default, str(fields[n].metadata.get("source", "")))
                for n in PRESET_FIELDS}
    if name not in REAL_ROPES:
        raise ParameterError(
            f"rope.preset {name!r} is not a rope preset; valid: {', '.join(ROPE_PRESETS)}"
        )
    return real_rope_rows(name)


def preset_values(name: str) -> dict[str, Any]:
    """Returns {field: value} of rope preset ``name`` (what ``[rope] preset = name`` sets)."""
    return {k: v for k, (v, _) in preset_rows(name).items()}
