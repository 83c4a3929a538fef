"""The numerics version: which computation of the objectives a run's numbers come from.

The same version, inputs and seed give the same bits. A change that moves computed
numbers (the simulator's step, a filter's edge treatment) raises :data:`NUMERICS_VERSION`
and says what changed in :data:`NUMERICS_CHANGES`. A run directory records the version it
was made with (``config.toml`` key ``numerics``; absent means version 1, the runs made
before it was recorded). A resume across versions is refused, since the checkpoint's
evaluations and new ones would not compare; commands that only read a run still work,
and those that re-simulate one say that their curves are from the current numerics.
"""

from __future__ import annotations

from typing import Any

NUMERICS_VERSION = 3
NUMERICS_CHANGES: dict[int, str] = {
    1: "the first recorded numerics (runs made before the version was recorded)",
    2: "the CFC filter treats the channel as at rest at its first value before the record "
    "(SAE J211 pre-time-zero data) instead of scipy's 9-sample odd padding; an output "
    "interval of at least 200 samples over the corridor",
    3: "a second-order step (leapfrog: forces see the velocity at the step's time, the "
    'joints\' damping is implicit midpoint) and dt = "auto" (at most 50 um of impactor '
    "travel and 5e-5 s a step; 3.33e-5 s at 1.5 m/s)",
}
"""What each version changed, in one line (shown when a run of another version is met)."""


def run_numerics(config: dict[str, Any]) -> int:
    """The numerics version a run's ``config.toml`` records (1 when it records none)."""
    value = config.get("numerics", 1)
    return value if isinstance(value, int) and not isinstance(value, bool) else 1


def resume_refusal(run_dir: object, config: dict[str, Any]) -> str | None:
    """The one-line refusal of resuming a run made with other numerics, or None."""
    made = run_numerics(config)
    if made == NUMERICS_VERSION:
        return None
    return (
        f"refusing to resume {run_dir}: it was made with numerics version {made} and this "
        f"pedopt computes with version {NUMERICS_VERSION} ({NUMERICS_CHANGES[NUMERICS_VERSION]}), "
        "so its evaluations and new ones would not compare; start a new run with --out "
        "(report, injury and export still read this one)"
    )


def resimulation_note(run_dir: object, config: dict[str, Any]) -> str | None:
    """A one-line note for a command that re-simulates a run of other numerics, or None."""
    made = run_numerics(config)
    if made == NUMERICS_VERSION:
        return None
    return (
        f"note: {run_dir} was made with numerics version {made}; curves simulated here use "
        f"version {NUMERICS_VERSION} ({NUMERICS_CHANGES[NUMERICS_VERSION]}), so they can "
        "differ slightly from the run's own numbers"
    )
