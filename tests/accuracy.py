"""The simulator's accuracy at its default step, against a converged reference.

The reference is the same equations (the compiled kernel, tested equal to the numpy
engine) at dt/16 and dt/32, Richardson-extrapolated for the kernel's order
(:data:`ORDER`, 2 since numerics version 3): ``ref = (4 y(dt/32) - y(dt/16)) / 3``. Its
own error is estimated as the RMS difference between that extrapolation and the next
finer one (from dt/32 and dt/64); it must be at most a tenth of the default step's error
(:data:`MARGIN`).
(A coarser estimate, from dt/4 and dt/8, failed on four_point at 5 m/s under version 2:
there dt/4 is not yet in the asymptotic range, since a contact event falls differently
within the step, and that estimate measures dt/4's error, not the reference's.) Curves
are the rig's measured channel (the segment moment, or the measured force) on a common
deflection grid, as
``tests/test_simulator.py::test_time_step_convergence`` compares them.

The cases: every shipped configuration (``configs/studies/leg.toml`` and ``thigh.toml``,
which include the verification cases leg_mid_span and thigh_distal_third) at the Table 4
design, and the verification rigs four_point and pivot_pad (``tests/simcases.py``) at the
parameter-space midpoint, each at :data:`SPEEDS`. Used by ``tests/test_accuracy.py`` and
``tools/accuracy_table.py``.
"""

from __future__ import annotations

import csv
import dataclasses
import tempfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
from simcases import REPO, four_point_rig_dict, load, pivot_pad_rig_dict, uniform_model_dict

from pedopt.model import Characteristics
from pedopt.numerics import NUMERICS_VERSION
from pedopt.sim.rig import Rig
from pedopt.sim.simulate import (
    auto_step,
    max_ram_speed,
    output_interval_for,
    simulate,
    time_to_travel,
)
from pedopt.sim.types import DEFAULT_OUTPUT_INTERVAL_S, OK, SimOptions
from pedopt.study import Study, load_study

SPEEDS = (0.01, 1.5, 5.0)
"""Ram speeds (m/s) the accuracy rule is held at (issue 24): quasi-static, the paper's
test speed, and the fast end of the speeds the model is used at."""
SHIPPED = ("leg_proximal_third", "leg_mid_span", "leg_distal_third")
SHIPPED += ("thigh_distal_third", "thigh_mid_span")
VERIFICATION = ("four_point", "pivot_pad")
CASES = SHIPPED + VERIFICATION
ORDER = 2
"""The step's order of accuracy (numerics version 3: leapfrog with implicit-midpoint joint
damping; version 2's semi-implicit Euler was first order), for the Richardson weights."""
REFINEMENTS = (1, 2, 16, 32, 64)
"""Step divisors run per case: the default step, one halving (to show the order), the
reference's two steps and the one more that estimates the reference's own error (dt/16
and dt/32 since version 3: from dt/8, the reference was only 8 times more accurate than the
second-order default step on thigh_distal_third at 5 m/s)."""
MARGIN = 10.0
"""The reference must be at least this many times more accurate than the default step
(issue 24, section 1)."""
RULE_PCT = 0.01
"""A change of the numerics may raise a case's RMS error by at most this (% of peak;
issue 24, section 1)."""
GRID_POINTS = 801  # as test_time_step_convergence: 0.05 mm spacing over 40 mm
VERIFICATION_TRAVEL_M = 0.015  # as test_time_step_convergence for the made-up rigs
QUASI_STATIC_TRAVEL_M = 0.01
"""Travel at 0.01 m/s (assumption, for cost: about 1.1 s of simulated time, 1.4 M steps at
dt/64 = 7.8e-7 s). The shipped limbs' skin is still indenting at 10 mm (peaks of 4-8 Nm);
the skinless verification rigs bend the chain (peaks of about 160 Nm and 1.4 kN)."""
QUASI_STATIC_RAMP_S = 0.2  # as quasi_static_options in test_simulator: a smooth start
QUASI_STATIC_OUTPUT_S = 2e-3  # as quasi_static_options: 0.02 mm of travel per sample
BASELINE = REPO / "tests" / "data" / "accuracy_baseline.csv"
REPLACED = REPO / "tests" / "data" / "accuracy_numerics2.csv"
"""The errors of the kernel numerics version 3 replaced (semi-implicit Euler, 1e-5 s),
which version 3 was accepted against; kept so that the tests still hold it."""
BASELINE_COLUMNS = ("case", "speed_m_s", "dt_s", "rms_error_pct_of_peak", "peak_error_pct")


@dataclass(frozen=True)
class Accuracy:
    """One case's default-step error against the reference (all % of the reference's peak)."""

    case: str
    speed: float
    dt: float
    rms_pct: float  # RMS of y(dt) - ref
    peak_pct: float  # signed: max|y(dt)| - max|ref|
    half_rms_pct: float  # RMS of y(dt/2) - ref (about a quarter of rms_pct, second order)
    reference_rms_pct: float  # RMS of Richardson(dt/16, dt/32) - Richardson(dt/32, dt/64)
    peak: float  # the reference's peak |value| (Nm or N)
    unit: str

    @property
    def margin(self) -> float:
        """How many times more accurate the reference is than the default step."""
        return self.rms_pct / self.reference_rms_pct if self.reference_rms_pct > 0 else np.inf

    @property
    def halving(self) -> float:
        """Error at dt over error at dt/2: 4 for a second-order step (2 for first order)."""
        return self.rms_pct / self.half_rms_pct


@cache
def _verification_rigs() -> dict[str, tuple]:
    # simcases writes the made-up model and rig files and reads them back through pedopt
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        return {
            "four_point": load(root / "fp", uniform_model_dict(6), four_point_rig_dict()),
            "pivot_pad": load(root / "pv", uniform_model_dict(5), pivot_pad_rig_dict()),
        }


@cache
def _study(segment: str) -> Study:
    return load_study(segment)


def setup(case: str, speed: float) -> tuple[Rig, Characteristics, SimOptions]:
    """The rig, the design and the default-step options of one case at one ram speed."""
    if case in VERIFICATION:
        _, space, rig = _verification_rigs()[case]
        chars = space.decode(space.midpoint())
        # the step dt = "auto" takes, sampled as a study samples its corridors: at least
        # 200 samples over the travel
        dt = auto_step(max_ram_speed(rig.spec, speed), DEFAULT_OUTPUT_INTERVAL_S)
        duration = time_to_travel(rig.spec, VERIFICATION_TRAVEL_M, speed)
        every = output_interval_for(duration, dt, DEFAULT_OUTPUT_INTERVAL_S)
        options = SimOptions(
            travel=VERIFICATION_TRAVEL_M,
            ram_speed=speed,
            dt=dt,
            output_interval=every,
            engine="numba",
        )
    else:
        study = _study(case.split("_", 1)[0])
        rig = study.rigs[case]
        chars = study.space.decode(study.space.table4())
        options = study.sim_options(case, ram_speed=speed, engine="numba")  # dt = "auto"
    if speed == SPEEDS[0]:  # quasi-static: as quasi_static_options in test_simulator
        options = dataclasses.replace(
            options,
            travel=QUASI_STATIC_TRAVEL_M,
            ram_ramp_time=QUASI_STATIC_RAMP_S,
            output_interval=QUASI_STATIC_OUTPUT_S,
        )
    return rig, chars, options


def channel(rig: Rig) -> tuple[str, str]:
    """What the rig measures, and its unit: the segment moment, or the measured force."""
    return ("moment", "Nm") if rig.spec.quantity == "moment" else ("measured_force", "N")


def curve(rig: Rig, chars: Characteristics, options: SimOptions, divisor: int) -> np.ndarray:
    """The measured channel at step ``options.dt / divisor`` on the common deflection grid.

    The output interval stays that of the default step, so every refinement is sampled
    at the same times (a whole number of the finer steps).
    """
    res = simulate(rig, chars, dataclasses.replace(options, dt=options.dt / divisor))
    if res.status[0] != OK:
        raise RuntimeError(f"{res.configuration} at dt/{divisor}: {res.status_names()[0]}")
    ok = np.isfinite(res.deflection[0])
    grid = np.linspace(0.0, options.travel, GRID_POINTS)
    values = getattr(res, channel(rig)[0])[0, ok]
    return np.interp(grid, res.deflection[0, ok], values)


def richardson(fine: np.ndarray, coarse: np.ndarray) -> np.ndarray:
    """Extrapolation of two curves a step halving apart, for a step of :data:`ORDER`."""
    gain = 2.0**ORDER
    return (gain * fine - coarse) / (gain - 1.0)


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2)))


@cache
def measure(case: str, speed: float) -> Accuracy:
    """Run one case at every step of :data:`REFINEMENTS` and compare with the reference."""
    rig, chars, options = setup(case, speed)
    y = {k: curve(rig, chars, options, k) for k in REFINEMENTS}
    reference = richardson(y[32], y[16])
    finer = richardson(y[64], y[32])
    peak = float(np.abs(reference).max())
    pct = 100.0 / peak
    return Accuracy(
        case=case,
        speed=speed,
        dt=options.dt,
        rms_pct=rms(y[1] - reference) * pct,
        peak_pct=(float(np.abs(y[1]).max()) - peak) * pct,
        half_rms_pct=rms(y[2] - reference) * pct,
        reference_rms_pct=rms(reference - finer) * pct,
        peak=peak,
        unit=channel(rig)[1],
    )


def read_baseline(path: Path = BASELINE) -> dict[tuple[str, float], dict[str, float]]:
    """The stored default-step errors by (case, speed)."""
    lines = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    rows = {}
    for row in csv.DictReader(lines):
        rows[(row["case"], float(row["speed_m_s"]))] = {
            k: float(row[k]) for k in BASELINE_COLUMNS[2:]
        }
    return rows


def write_baseline(results: list[Accuracy], made: str, path: Path = BASELINE) -> None:
    """Store the measured default-step errors, with a header line saying how and when."""
    header = (
        f"# made {made} by tools/accuracy_table.py --write-baseline under numerics version "
        f"{NUMERICS_VERSION}: RMS and peak error (% of peak) of the default step against "
        f"Richardson (order {ORDER}) of y(dt/32) and y(dt/16), numba engine, Table 4 design "
        "(verification rigs: the space's midpoint), measured channel on the deflection grid "
        "(tests/accuracy.py)"
    )
    lines = [header, ",".join(BASELINE_COLUMNS)]
    for r in results:
        # the step in full: dt = "auto" gives divisions such as 1e-4 / 3
        lines.append(f"{r.case},{r.speed:g},{r.dt!r},{r.rms_pct:.6g},{r.peak_pct:.6g}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
