"""Parameter recovery: corridors simulated from a known design are matched again.

This tells users which variables the corridor data actually identify: the curves
are recovered (f1 <= 1%) while some parameters, e.g. of a restraint that barely
bends in either configuration, may land far from the truth. The claims of
docs/results.md are asserted here: f1 < 1 % and inside the band over 95 %; the mid and
distal damping within a few percent is a strict expected failure (measured miss).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pedopt.corridors import synthetic_corridor, write_corridor
from pedopt.objectives import measured_moment, resample
from pedopt.optimise.driver import execute, start_run
from pedopt.optimise.settings import load_settings, settings_from_dict
from pedopt.sim.simulate import simulate
from pedopt.study import load_study


def _recovery_settings():
    # the default DOE and population; fewer generations than a full calibration
    table = load_settings("default").to_dict()
    table.pop("profile")
    table["termination"].update(max_generations=60, max_evaluations=8000)
    return settings_from_dict(table, "recovery", "test_recovery")


@pytest.fixture(scope="module")
def recovery(tmp_path_factory):
    """The thigh calibrated against corridors simulated from its parameter-space midpoint:
    the front's best design, its variables' errors (fraction of range) and a table."""
    tmp_path = tmp_path_factory.mktemp("recovery")
    settings = _recovery_settings()
    truth_study = load_study("thigh")
    space = truth_study.space
    truth = space.midpoint()  # a known design well inside the bounds
    corridor_dir = tmp_path / "synthetic"
    for name, rig in truth_study.rigs.items():
        c = truth_study.corridors[name]
        res = simulate(
            rig,
            space.decode(truth),
            truth_study.sim_options(name, output_interval=settings.output_interval_s),
        )
        moment = measured_moment(res, settings.objectives.moment_filter_cfc)
        curve = resample(np.nanmax(res.deflection, axis=0), moment, c.deflection_m)[0]
        write_corridor(synthetic_corridor(name, c.deflection_mm, curve, template=c), corridor_dir)

    result = execute(
        start_run("thigh", settings, out_dir=tmp_path / "run", corridor_dir=corridor_dir)
    )
    front = pd.read_csv(result.run_dir / "pareto.csv")
    best = front.sort_values("f1").iloc[0]
    recovered = best[space.names].to_numpy(dtype=float)
    error = np.abs(recovered - truth[0]) / (space.upper - space.lower)
    report = "\n".join(
        f"  {n:22s} true {t:10.4g} recovered {r:10.4g} |err| {e * 100:5.1f}% of range"
        for n, t, r, e in zip(space.names, truth[0], recovered, error, strict=True)
    )
    print(f"\nparameter recovery (thigh, f1 = {best.f1:.4f}):\n{report}")
    return best, dict(zip(space.names, error, strict=True)), report


@pytest.mark.slow
def test_thigh_curves_recovered_from_synthetic_corridors(recovery):
    best, _, report = recovery
    assert best.f1 <= 0.01, f"curves not recovered: f1 = {best.f1:.4f}\n{report}"
    # the synthetic corridors come from the design, so the front also reaches inside them
    assert best.thigh_mid_span_inside >= 0.95 and best.thigh_distal_third_inside >= 0.95


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="measured miss (docs/results.md): two moment-deflection curves do not identify "
    "the restraints' damping; under numerics version 3 the best design's mid damping comes "
    "back 4.4 % of its range from the truth, the distal 14.5 % (under version 2 that run "
    "missed the band instead, 91 % inside); one seeded run, so which variables land close "
    "is the search's",
)
def test_thigh_damping_recovered_from_synthetic_corridors(recovery):
    _, error, report = recovery
    # "within a few percent" of its range; 5 % taken as "a few"
    for name in ("mid_damping", "distal_damping"):
        assert error[name] <= 0.05, (
            f"{name} recovered {error[name] * 100:.1f}% of range away\n{report}"
        )
