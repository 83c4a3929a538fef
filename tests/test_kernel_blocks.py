"""The compiled kernel's blocks of lanes: a design's numbers do not depend on its block.

Designs run LANES at a time, lane by lane in the reference's order, so a batch that
spans several blocks (with designs that stop, diverge or finish beside each other)
equals its designs one by one to the last bit, and a contact table longer than the
vector loop's slots takes the wider compiled block and still matches the numpy engine.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from simcases import (
    load,
    pivot_pad_rig_dict,
    random_designs,
    shipped,
    shipped_rig,
    uniform_model_dict,
)
from test_simulator import FIELDS, assert_results_equal, concat, stiff, take

from pedopt.sim import kernel
from pedopt.sim.simulate import simulate
from pedopt.sim.types import DIVERGED, OK, STOPPED, SimOptions

pytestmark = pytest.mark.skipif(not kernel.available(), reason="numba missing")


def _identical(a, b) -> None:
    np.testing.assert_array_equal(a.status, b.status)
    for f in FIELDS:
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f
    for key in a.stop:
        assert np.array_equal(a.stop[key], b.stop[key], equal_nan=True), key


def test_a_batch_across_blocks_equals_its_designs_alone():
    _, space = shipped("leg")
    n = kernel.LANES + 3  # two blocks, the second mostly spare lanes
    chars = concat(
        space.decode(random_designs(space, n - 1, seed=21)), stiff(space.decode(space.table4()))
    )
    stops = np.full(n, np.inf)
    stops[[2, kernel.LANES + 1]] = [40.0, 60.0]  # stop mid-run beside running designs
    options = SimOptions(travel=0.03, stop_moment=stops, engine="numba")
    rig = shipped_rig("leg", "mid_span")
    batch = simulate(rig, chars, options)
    assert {OK, STOPPED, DIVERGED} <= set(batch.status.tolist()), batch.status
    for i in range(n):
        alone = simulate(
            rig, chars.take([i]), dataclasses.replace(options, stop_moment=stops[i : i + 1])
        )
        _identical(alone, take(batch, i))


def test_a_table_longer_than_the_vector_slots_matches_numpy(tmp_path):
    rig_d = pivot_pad_rig_dict()
    points = kernel.TABLE_SLOTS + 2
    rig_d["pad"]["penetration_mm"] = list(np.linspace(1.0, 12.0, points))
    rig_d["pad"]["stress_Pa"] = list(np.geomspace(1.0e5, 4.0e7, points))
    _, space, rig = load(tmp_path, uniform_model_dict(5), rig_d)
    assert rig.pad_xs.size > kernel.TABLE_SLOTS
    chars = space.decode(np.vstack([space.midpoint(), random_designs(space, 3, 5)]))
    options = SimOptions(travel=0.008)
    ref = simulate(rig, chars, dataclasses.replace(options, engine="numpy"))
    fast = simulate(rig, chars, dataclasses.replace(options, engine="numba"))
    assert (ref.status == OK).all()
    assert_results_equal(ref, fast, rtol=1e-9)
