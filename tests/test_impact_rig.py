"""Consistency with the rig: the impact engine's limb on the bending rig matches simulate.

The leg and thigh of the impact model (maximal coordinates, penalty pins, the same force
laws) are placed on the shipped rig and struck by its ram; ``pedopt simulate`` runs the
same design (the paper's Table 4) on the same rig. The penalty pins are the one modelling
difference: at the impact model's 2e7 N/m they add a little compliance (ram force RMS
difference 1.4 % of the peak on the leg, 3.9 % on the thigh, measured); at 1e8 N/m (and
dt 5e-6 s, which the stiffer pins need) the RMS difference is 0.3 % and 0.9 % (measured),
inside the tolerances below.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pedopt.impact import rigcheck
from pedopt.impact.model import limb_from_chars
from pedopt.sim.simulate import simulate
from pedopt.study import load_study

STIFF_PIN_N_M = 1e8
DT_S = 5e-6


@pytest.mark.parametrize(
    ("segment", "configuration"), [("leg", "leg_mid_span"), ("thigh", "thigh_mid_span")]
)
def test_the_impact_engine_on_the_rig_reproduces_simulate(segment, configuration):
    study = load_study(segment)
    chars = study.space.decode(study.space.table4(), check_bounds=False)
    rig = study.rigs[configuration]
    options = study.sim_options(configuration)
    res = simulate(rig, chars, options)
    nan = np.full((3, 1), np.nan)
    limb = limb_from_chars(segment, chars, np.full((3, 1), np.inf), 0.06, nan, ("t4",), "test")
    chain = replace(rigcheck.build_chain(rig, limb), pin_k=STIFF_PIN_N_M, res_k=STIFF_PIN_N_M)
    chain, q = rigcheck.rest(chain)
    h = rigcheck.run(chain, q, options.travel, DT_S, options.output_interval)
    k = min(res.time.size, h["time"].size)
    assert np.allclose(h["time"][:k], res.time[:k], atol=1e-9)
    # the same resting pose: both solve the static equilibrium on the supports
    assert np.allclose(h["phi"][0, :, 0], res.angle[0, 0], atol=1e-6)
    sim_f, imp_f = res.ram_force[0, :k], h["ram_force"][:k, 0]
    ok = np.isfinite(sim_f)
    peak = np.max(sim_f[ok])
    assert peak > 3000.0  # N: the ram really bent the specimen
    assert np.sqrt(np.mean((sim_f[ok] - imp_f[ok]) ** 2)) < 0.02 * peak
    assert np.max(imp_f[ok]) == pytest.approx(peak, rel=0.03)
    last = np.flatnonzero(ok)[-1]
    assert np.allclose(h["phi"][last, :, 0], res.angle[0, last], rtol=0.01, atol=1e-3)
