"""Tables of docs/model.md computed from the code, never typed.

Each table is rendered by a function of :data:`TABLES` and written into the page
between ``<!-- generated:NAME -->`` and ``<!-- /generated:NAME -->``. The shipped
studies (``configs/studies/leg.toml``, ``thigh.toml``) with the shipped corridors
supply every input, so a change of the model, the rigs or the physics changes the
page when the tool is run, and ``tests/test_model_spec.py`` fails until it is.

    python tools/model_tables.py            # rewrite the generated blocks of docs/model.md
    python tools/model_tables.py --check    # exit 1 if a block is stale (nothing written)
    python tools/model_tables.py --only layout --only levelling

The arm-drift table runs 20 simulations (five configurations at four ram speeds, the
slowest about 420 000 steps); about 10 s once the compiled kernel is cached.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable
from functools import cache
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:  # run as a script from anywhere: the package next to it
    sys.path.insert(0, str(REPO))

from pedopt.sim.simulate import prepare, simulate  # noqa: E402
from pedopt.sim.types import OK  # noqa: E402
from pedopt.study import Study, load_study  # noqa: E402

PAGE = REPO / "docs" / "model.md"
SEGMENTS = ("leg", "thigh")
DRIFT_SPEEDS = (0.01, 0.1, 1.5, 5.0)
"""Ram speeds of the arm-drift table (m/s): quasi-static to above the tests' 1.5 m/s,
the speeds tests/test_simulator.py checks the arms at."""
FAST_SPEED = 1.5
"""The one speed the quick test recomputes (the paper's test speed, ~3000 steps a run)."""
MM = 1e3


@cache
def study(segment: str) -> Study:
    """The shipped study of a segment, with the shipped corridors."""
    return load_study(segment)


def configurations() -> list[tuple[str, Study]]:
    """(configuration name, its study) of every shipped configuration, leg first."""
    return [(name, study(seg)) for seg in SEGMENTS for name in study(seg).configurations]


def levelling_table() -> str:
    """The in-plane turn that levels each specimen's axles, and the levelled span."""
    lines = [
        "| segment | axle line before levelling, atan2(dw, du) (deg) | specimen turned by (deg) "
        "| levelled span (mm) |",
        "|---|---|---|---|",
    ]
    for seg in SEGMENTS:
        rig = next(iter(study(seg).rigs.values()))  # the same for every location
        level = np.degrees(rig.level_angle_rad)
        lines.append(f"| {seg} | {level:+.3f} | {-level:+.3f} | {rig.span * MM:.2f} |")
    return "\n".join(lines)


def layout_table() -> str:
    """Per configuration: where the ram and its grip sit, and the facets under the ram."""
    lines = [
        "| configuration | ram at span fraction | nose axis from proximal axle (mm) "
        "| nearest joint | nose axis from it, along u (mm, + distal) | grip section "
        "| facets kept | facet area (mm^2) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, st in configurations():
        rig = st.rigs[name]
        nose = float(rig.nose_u[0])
        j = int(np.argmin(np.abs(rig.joint[:, 0] - nose)))
        area = np.unique(np.round(rig.facet_area * 1e6, 1))
        lines.append(
            f"| {name} | {rig.ram_position:.4f} | {(nose - rig.support_u[0]) * MM:.2f} "
            f"| {rig.restraint_names[j]} | {(nose - rig.joint[j, 0]) * MM:+.2f} "
            f"| {rig.body_names[int(rig.grip_body[0])]} | {rig.facet_body.size} "
            f"| {', '.join(f'{a:.1f}' for a in area)} |"
        )
    return "\n".join(lines)


def bodies_table() -> str:
    """The simulated bodies: section mass and inertia with the cups merged into the ends."""
    lines = [
        "| segment | body | mass (kg) | in-plane inertia about its CG (kg m^2) "
        "| CG (u, w) in the levelled rig frame (mm) |",
        "|---|---|---|---|---|",
    ]
    for seg in SEGMENTS:
        rig = next(iter(study(seg).rigs.values()))
        for i, body in enumerate(rig.body_names):
            u, w = rig.body_cg[i] * MM
            lines.append(
                f"| {seg} | {body} | {rig.body_mass[i]:.3f} | {rig.body_inertia[i]:.4e} "
                f"| ({u:.2f}, {w:.2f}) |"
            )
    return "\n".join(lines)


def drift_run(name: str, st: Study, speed: float) -> tuple[float, float]:
    """(largest arm drift in mm, largest axial contact load / largest ram force) of one run.

    The Table 4 design, up to the corridor's end, as tests/test_simulator.py's arm checks:
    drift is max |arm(t) - arm(0)| over the loaded history, the larger of the two arms.
    """
    corridor = st.corridors[name]
    end = corridor.max_deflection_m
    # every 1e-4 s (SimOptions' and the optimiser's default; finer at 5 m/s, where 200
    # samples over the corridor need it): the drift is a maximum over samples, and sparser
    # sampling (test_simulator samples every 0.15 mm of travel) reads the 0.01 m/s drift up
    # to 0.015 mm low
    options = st.sim_options(name, ram_speed=speed)
    res = simulate(st.rigs[name], st.space.decode(st.space.table4()), options)
    if res.status[0] != OK:
        raise RuntimeError(f"{name} at {speed} m/s: status {res.status_names()[0]}")
    d = res.deflection[0]
    keep = np.isfinite(d) & (d <= end + 1e-12)
    arm = res.arm[0][keep]
    drift = float(np.abs(arm - arm[0]).max()) * MM
    share = float(np.abs(res.axial_force[0][keep]).max() / res.ram_force[0][keep].max())
    return drift, share


def drift_cells(name: str, st: Study, speeds: tuple[float, ...]) -> list[tuple[str, float]]:
    """Formatted drift (mm, 3 decimals) and the axial share at each speed."""
    return [(f"{drift:.3f}", share) for drift, share in (drift_run(name, st, s) for s in speeds)]


def arm_drift_table() -> str:
    """Arm drift at the four speeds and the axial contact load's share of the ram force."""
    speeds = " / ".join(f"{s:g}" for s in DRIFT_SPEEDS)
    lines = [
        f"| configuration | arm drift at {speeds} m/s (mm, larger of the two arms) "
        "| largest axial contact load / largest ram force, over the speeds |",
        "|---|---|---|",
    ]
    for name, st in configurations():
        cells = drift_cells(name, st, DRIFT_SPEEDS)
        shares = [100 * s for _, s in cells]
        lines.append(
            f"| {name} | {' / '.join(c for c, _ in cells)} "
            f"| {min(shares):.1f}-{max(shares):.1f} % |"
        )
    return "\n".join(lines)


def problem_counts() -> str:
    """Sizes of the simulated problem of each configuration (steps at the rig's speed)."""
    lines = [
        "| configuration | bodies | restraints | decision variables | ram travel (mm) "
        '| step (dt = "auto") | steps at the rig\'s speed |',
        "|---|---|---|---|---|---|---|",
    ]
    for name, st in configurations():
        options = st.sim_options(name)
        p = prepare(st.rigs[name], st.space.decode(st.space.table4()), options)
        lines.append(
            f"| {name} | {p.n_bodies} | {p.n_bodies - 1} | {st.space.n_var} "
            f"| {options.travel * MM:.2f} | {options.dt:.3g} s | {p.n_steps} |"
        )
    return "\n".join(lines)


TABLES: dict[str, Callable[[], str]] = {
    "levelling": levelling_table,
    "bodies": bodies_table,
    "layout": layout_table,
    "problem": problem_counts,
    "arm-drift": arm_drift_table,
}


def block_pattern(name: str) -> re.Pattern[str]:
    """The generated block ``name`` of the page, markers included (group 1: its body)."""
    return re.compile(
        rf"(?s)<!-- generated:{re.escape(name)} -->\n(.*?)\n<!-- /generated:{re.escape(name)} -->"
    )


def block(text: str, name: str) -> str:
    """The body of the generated block ``name`` in ``text``."""
    found = block_pattern(name).search(text)
    if found is None:
        raise KeyError(f"{PAGE.name} has no block <!-- generated:{name} -->")
    return found.group(1)


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the generated block ``name`` holding ``body``."""
    block(text, name)  # raises when the markers are missing
    marked = f"<!-- generated:{name} -->\n{body}\n<!-- /generated:{name} -->"
    return block_pattern(name).sub(lambda _: marked, text, count=1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="report stale blocks, write nothing")
    parser.add_argument("--only", action="append", choices=list(TABLES), help="these tables")
    parser.add_argument("--page", type=Path, default=PAGE)
    args = parser.parse_args(argv)
    text = args.page.read_text(encoding="utf-8")
    new = text
    stale = []
    for name in args.only or list(TABLES):
        body = TABLES[name]()
        if block(new, name) != body:
            stale.append(name)
        new = replace_block(new, name, body)
    if args.check:
        for name in stale:
            print(f"{args.page}: generated block {name!r} is stale; run tools/model_tables.py")
        return 1 if stale else 0
    if new != text:
        args.page.write_text(new, encoding="utf-8")
    print(f"{args.page}: {len(stale)} block(s) rewritten ({', '.join(stale) or 'none'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
