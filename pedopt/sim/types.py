"""Types shared by the simulation engines and their callers: options, problem, result.

Nothing here chooses or runs an engine; both engines and every consumer of
their results import these definitions from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from pedopt.errors import UserError

if TYPE_CHECKING:
    from pedopt.sim.rig import Rig

OK, DIVERGED, STOPPED = 0, 1, 2
STATUS_NAMES = {OK: "ok", DIVERGED: "diverged", STOPPED: "stopped"}
ENERGY_TERMS = (
    "ram_work",
    "gravity_work",
    "restraint_elastic",
    "skin_elastic",
    "support_elastic",
    "kinetic",
    "damping_dissipated",
    "friction_dissipated",
    "support_dissipated",
    "skin_dissipated",
)
"""Energy bookkeeping, J since t = 0: the first two are work done on the specimen, the
rest where it went; their balance is a verification test."""
ENERGY_INPUTS = ("ram_work", "gravity_work")
# Columns of SimulationResult.energy, E_ and the term's name (both engines write by these).
(
    E_RAM_WORK,
    E_GRAVITY_WORK,
    E_RESTRAINT_ELASTIC,
    E_SKIN_ELASTIC,
    E_SUPPORT_ELASTIC,
    E_KINETIC,
    E_DAMPING_DISSIPATED,
    E_FRICTION_DISSIPATED,
    E_SUPPORT_DISSIPATED,
    E_SKIN_DISSIPATED,
) = range(len(ENERGY_TERMS))
# Slots of both engines' accumulated work (J): the ram's work on the specimen, then what
# the restraint damping, the support friction, the supports' damping and the skin dissipated.
WORK_RAM, WORK_DAMPING, WORK_FRICTION, WORK_SUPPORT, WORK_SKIN = range(5)
WORK_SIZE = 5
MOMENT_SUPPORTS = {"proximal": 0, "distal": 1, "mean": 2}
DEFAULT_OUTPUT_INTERVAL_S = 1e-4
"""History sampling when nothing sets it: 0.15 mm of ram travel at the paper's 1.5 m/s, so a
40 mm corridor gets 270 samples; a study refines it for shorter tests (Study.sim_options)."""


@dataclass(frozen=True)
class SimOptions:
    """How to run a bending simulation.

    ``travel`` is the impactor travel after first contact (m). ``moment_support``
    chooses the segment moment: the proximal or distal support reaction times its
    dynamic arm, or the mean of the two (``None``: the rig's measurement setting).
    ``stop_moment`` ends a design when its segment moment first reaches it.
    ``rate_limit``/``rate_exponent`` select the full-scale damping law (default
    ``inf``: linear damping, as in the bending optimisation). With
    ``tare_load_cells`` the reactions (and so the segment moment) are zeroed with
    the specimen resting on its supports, as load cells are before a test.
    ``ram_speed``/``ram_ramp_time`` override the rig's constant-speed motion (a ramp
    eases the impactor up to speed); ``ram_offset`` starts it that far short of the
    surface.
    """

    travel: float
    dt: float = 1e-5
    output_interval: float = DEFAULT_OUTPUT_INTERVAL_S
    gravity: bool = True
    moment_support: str | None = None
    stop_moment: float | np.ndarray | None = None
    rate_limit: float | np.ndarray = np.inf
    rate_exponent: float = 0.06
    ram_speed: float | None = None
    ram_ramp_time: float | None = None
    ram_offset: float = 0.0
    tare_load_cells: bool = True
    max_angle: float = 1.2
    max_rate: float = 2.0e3
    engine: str = "auto"

    def validate(self) -> None:
        """Raise a clear error for a bad option."""
        checks = [
            (self.travel > 0 and np.isfinite(self.travel), "travel", "a positive length in m"),
            (0 < self.dt <= 1e-3, "dt", "a step in (0, 1e-3] s"),
            (self.output_interval >= self.dt, "output_interval", f">= dt ({self.dt:g} s)"),
            (
                self.moment_support is None or self.moment_support in MOMENT_SUPPORTS,
                "moment_support",
                str(list(MOMENT_SUPPORTS)),
            ),
            (
                self.ram_speed is None or (self.ram_speed > 0 and np.isfinite(self.ram_speed)),
                "ram_speed",
                "a positive speed in m/s",
            ),
            (
                self.ram_ramp_time is None or self.ram_ramp_time >= 0,
                "ram_ramp_time",
                ">= 0 s",
            ),
            (self.engine in ("auto", "numpy", "numba"), "engine", "'auto', 'numpy' or 'numba'"),
        ]
        for ok, name, expected in checks:
            if not ok:
                value = getattr(self, name)
                shown = f"{float(value):g}" if isinstance(value, int | float) else repr(value)
                raise UserError(f"simulation option {name} = {shown}; expected {expected}")


@dataclass
class SimulationResult:
    """Downsampled histories of N designs; samples after a design ended are NaN."""

    configuration: str
    restraint_names: tuple[str, ...]
    time: np.ndarray  # (S,)
    deflection: np.ndarray  # (N, S) impactor travel since first contact, m
    ram_force: np.ndarray  # (N, S) impactor force along w, N
    support_force: np.ndarray  # (N, S) sum of the (tared) support reactions, N
    axial_force: np.ndarray  # (N, S) axial (u) component of the surface contact forces, N
    reaction: np.ndarray  # (N, S, 2) proximal, distal support normal force, N
    arm: np.ndarray  # (N, S, 2) dynamic moment arms, m
    moment: np.ndarray  # (N, S) segment moment, Nm
    angle: np.ndarray  # (N, S, J) restraint angles, rad
    elastic: np.ndarray  # (N, S, J) elastic restraint torque, Nm
    damping: np.ndarray  # (N, S, J) damping restraint torque, Nm
    energy: np.ndarray  # (N, S, len(ENERGY_TERMS)) J, relative to t = 0
    status: np.ndarray  # (N,) OK / DIVERGED / STOPPED
    stop: dict[str, np.ndarray] = field(default_factory=dict)
    force_channel: str = "impactor"  # what the rig measures as force: impactor or supports

    @property
    def measured_force(self) -> np.ndarray:
        """(N, S) the force the rig measures: the impactor's, or the summed support reactions."""
        return self.support_force if self.force_channel == "supports" else self.ram_force

    @property
    def n_designs(self) -> int:
        return self.deflection.shape[0]

    def status_names(self) -> list[str]:
        return [STATUS_NAMES[int(s)] for s in self.status]

    def frame(self, design: int) -> pd.DataFrame:
        """One design's histories as a table (units in the column names)."""
        cols = {
            "time_s": self.time,
            "deflection_mm": self.deflection[design] * 1e3,
            "moment_Nm": self.moment[design],
            "ram_force_N": self.ram_force[design],
            "support_force_N": self.support_force[design],
            "axial_contact_force_N": self.axial_force[design],
            "reaction_proximal_N": self.reaction[design, :, 0],
            "reaction_distal_N": self.reaction[design, :, 1],
            "arm_proximal_mm": self.arm[design, :, 0] * 1e3,
            "arm_distal_mm": self.arm[design, :, 1] * 1e3,
        }
        for k, name in enumerate(self.restraint_names):
            cols[f"{name}_angle_rad"] = self.angle[design, :, k]
            cols[f"{name}_elastic_Nm"] = self.elastic[design, :, k]
            cols[f"{name}_damping_Nm"] = self.damping[design, :, k]
        df = pd.DataFrame(cols)
        return df[np.isfinite(df["deflection_mm"])]


@dataclass(frozen=True)
class Problem:
    """Everything both engines need: rig arrays, per-design tables, motion, initial state.

    Sizes: N designs, B bodies, J = B - 1 restraints of K points, P contact points,
    F facets, S steps. Generalised coordinates per design are ``(u, w)`` of joint 0
    and the B absolute body angles.
    """

    rig: Rig
    options: SimOptions
    n_steps: int
    record_every: int
    moment_support: int  # index into MOMENT_SUPPORTS' values
    ram_travel: np.ndarray  # (S + 1,) impactor travel at each step, m
    ram_velocity: np.ndarray  # (S + 1,) m/s
    q0: np.ndarray  # (N, 2 + B)
    ram_w0: np.ndarray  # (N,)
    support_u0: np.ndarray  # (N, 2) axle u at rest (axial springs' rest position)
    r_xs: np.ndarray  # (N, J, K)
    r_ys: np.ndarray
    r_slopes: np.ndarray  # (N, J, K) segment slopes of the restraint tables
    damping: np.ndarray  # (N, J)
    rate_limit: np.ndarray  # (N, J)
    c_xs: np.ndarray  # (N, P) contact (skin or pad) penetration table, m
    c_ys: np.ndarray  # (N, P) stress, Pa
    c_slopes: np.ndarray  # (N, P)
    c_damping: np.ndarray  # (N,) contact damping stress per penetration rate, Pa s/m
    stop_moment: np.ndarray  # (N,) inf when unused
    cg_local: np.ndarray  # (B, 2) from the parent point
    link_local: np.ndarray  # (max(B - 2, 0), 2) joint k - 1 -> joint k on body k, k = 1..B-2
    facet_local: np.ndarray  # (F, 2) from the owning body's parent point
    support_local: np.ndarray  # (2, 2) axle from its body's parent point
    grip_local: np.ndarray  # (K, 2) grip anchors from their bodies' parent points
    grip_u0: np.ndarray  # (N, K) anchors' u at rest
    gravity: float

    @property
    def n_designs(self) -> int:
        return self.q0.shape[0]

    @property
    def n_bodies(self) -> int:
        return self.q0.shape[1] - 2


def segment_moment(reaction: np.ndarray, arm: np.ndarray, support: str | int) -> np.ndarray:
    """Segment moment from support reactions and dynamic arms (last axis: prox, distal)."""
    per_support = reaction * arm
    which = MOMENT_SUPPORTS[support] if isinstance(support, str) else int(support)
    return per_support.mean(axis=-1) if which == 2 else per_support[..., which]
