"""The selection rule picks the front member the README documents, on a front where rules disagree.

README (Selection): ``selected.json`` holds the front member that minimises
``max(w_i * f_i)`` on the front normalised to [0, 1], weights (0.9, 0.1); the
``knee`` rule is the farthest point from the line joining the two extremes;
ties go to the smaller f1.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pedopt.config import load_toml
from pedopt.optimise.driver import Progress, execute, start_run
from pedopt.optimise.select import (
    STIFFNESS_RATIO_LIMIT,
    extend_front,
    pareto_indices,
    select,
    stiffness_flags,
)
from pedopt.optimise.settings import load_settings

W = (0.9, 0.1)
# f1 range 0.03..0.14 (0.11), f2 range 0.1..0.7 (0.6); normalised:
#   f1n = 0, 1/11, 2/11, 5/11, 1        f2n = 1, 5/6, 4/6, 2/6, 0
FRONT = np.array([[0.03, 0.7], [0.04, 0.6], [0.05, 0.5], [0.08, 0.3], [0.14, 0.1]])
# max(0.9 f1n, 0.1 f2n):   0.1, 0.0833 (= 0.1 * 5/6 > 0.9/11 = 0.0818), 0.164, 0.409, 0.9 -> 1
ASF = 1
# max(0.9 f1, 0.1 f2) on the raw front: 0.07, 0.06, 0.05, 0.072, 0.126            -> 2
ASF_UNNORMALISED = 2
# 0.9 f1n + 0.1 f2n:       0.1, 0.165, 0.230, 0.443, 0.9                          -> 0
WEIGHTED_SUM = 0
# distance to the line f1n + f2n = 1: |f1n + f2n - 1| / sqrt 2 ~ 0, 0.076, 0.152, 0.212, 0 -> 3
KNEE = 3


def test_the_front_separates_the_rules():
    """The hand-computed picks above, recomputed: four rules, four different members."""
    Fn = (FRONT - FRONT.min(0)) / np.ptp(FRONT, axis=0)
    w = np.array(W)
    assert np.argmin(np.max(Fn * w, axis=1)) == ASF
    assert np.argmin(np.max(FRONT * w, axis=1)) == ASF_UNNORMALISED
    assert np.argmin(np.sum(Fn * w, axis=1)) == WEIGHTED_SUM
    assert np.argmax(np.abs(Fn.sum(axis=1) - 1.0)) == KNEE
    assert len({ASF, ASF_UNNORMALISED, WEIGHTED_SUM, KNEE}) == 4


def test_asf_picks_the_documented_member():
    assert select(FRONT, "asf", W) == ASF


def test_knee_picks_the_documented_member():
    assert select(FRONT, "knee", W) == KNEE


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_pick_follows_the_member_not_its_row(seed):
    order = np.random.default_rng(seed).permutation(len(FRONT))
    shuffled = FRONT[order]
    assert order[select(shuffled, "asf", W)] == ASF
    assert order[select(shuffled, "knee", W)] == KNEE


def test_larger_weight_makes_its_objective_more_important():
    # f2 weighted up: the ASF moves to the low-f2 end of the front
    # max(0.1 f1n, 0.9 f2n): 0.9, 0.75, 0.6, 0.3, 0.1 -> member 4
    assert select(FRONT, "asf", (0.1, 0.9)) == 4


def test_ties_go_to_the_smaller_f1():
    # normalised (1, 0) and (0, 1): equal weights tie at 0.5
    F = np.array([[0.2, 0.0], [0.1, 1.0]])
    assert select(F, "asf", (0.5, 0.5)) == 1
    assert select(F[::-1], "asf", (0.5, 0.5)) == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_front_grown_chunk_by_chunk_is_the_front_of_every_row(seed):
    """extend_front, as the driver calls it at every generation, against pareto_indices over
    all rows: ties, exact duplicates (old and new), penalised rows and a chunk that adds
    nothing to the front."""
    rng = np.random.default_rng(seed)
    penalty = 10.0
    f1 = rng.random(600)
    # near a trade-off line, coarse: a front of many members, ties and duplicates
    F = np.round(np.column_stack([f1, 1.0 - f1 + 0.2 * rng.random(600)]), 2)
    F[rng.random(600) < 0.05] = penalty
    F[300:340] = F[100:140]  # a chunk of repeats
    F[340:360] = 1.5  # a chunk dominated by everything before it
    front, start = np.empty(0, dtype=np.intp), 0
    for stop in (0, 1, 40, 100, 160, 300, 340, 360, 361, 600):
        front = extend_front(front, F[:stop], start, penalty)
        start = stop
        assert np.array_equal(front, pareto_indices(F[:stop], penalty)), stop
    assert front.size > 10


def test_unknown_rule_is_refused():
    with pytest.raises(ValueError, match="'asf' or 'knee'"):
        select(FRONT, "nearest", W)


# ------------------------------------------------------------------ a real run


def _documented_pick(front: pd.DataFrame, rule: str, weights: list[float]) -> int:
    """The README's rule, written out again from pareto.csv (row loop, no pedopt code)."""
    f1, f2 = front["f1"].to_numpy(float), front["f2"].to_numpy(float)
    lo1, hi1, lo2, hi2 = f1.min(), f1.max(), f2.min(), f2.max()
    best, best_key = -1, None
    for i in range(len(front)):
        n1 = (f1[i] - lo1) / (hi1 - lo1) if hi1 > lo1 else 0.0
        n2 = (f2[i] - lo2) / (hi2 - lo2) if hi2 > lo2 else 0.0
        assert rule == "asf"
        key = (max(weights[0] * n1, weights[1] * n2), f1[i])
        if best_key is None or key < best_key:
            best, best_key = i, key
    return best


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("selection") / "run"
    run = start_run("thigh", load_settings("quick"), out_dir=out, progress=Progress(False))
    execute(run)
    return out


def test_selected_json_holds_the_member_the_rule_picks(quick_run):
    front = pd.read_csv(quick_run / "pareto.csv")
    selected = json.loads((quick_run / "selected.json").read_text())
    config = load_toml(quick_run / "config.toml")["settings"]["selection"]
    assert config["rule"] == selected["rule"] == "asf"
    assert selected["weights"] == config["weights"]
    assert len(front) >= 3, "a front this small cannot tell selection rules apart"
    i = _documented_pick(front, config["rule"], config["weights"])
    row = front.iloc[i]
    assert selected["eval"] == int(row["eval"])
    assert selected["f1"] == float(row["f1"]) and selected["f2"] == float(row["f2"])
    for name, value in selected["variables"].items():
        assert value == float(row[name]), name


# ------------------------------------------------------------------ stiffness flags


def _restraint(angles, moments):
    return {"angle_rad": angles, "moment_Nm": moments, "damping_Nms": 1.0}


def test_a_plateau_before_a_jump_is_flagged_with_its_numbers():
    # slopes 100, 0 (plateau), 3760 Nm/rad; the last segment, into the fixed point, is a stop
    chars = {"mid_restraint": _restraint([0, 0.1, 0.2, 0.3, 0.6], [0, 10, 10, 386, 5000])}
    flags = stiffness_flags(chars)
    assert [(f["segment"], f["neighbour"]) for f in flags] == [(2, 1), (2, 3)]
    for f in flags:
        assert f["characteristic"] == "mid_restraint" and f["ratio"] is None
        assert f["stiffness"] == 0.0 and f["unit"] == "Nm/rad"
        assert f["limit"] == STIFFNESS_RATIO_LIMIT
        assert "ratio infinite" in f["message"]
    assert flags[1]["neighbour_stiffness"] == pytest.approx(3760.0)
    assert "376 Nm over 0.1 rad" in flags[1]["message"]
    json.dumps(flags, allow_nan=False)  # selected.json stays strict JSON


def test_progressive_stiffening_and_the_fixed_last_point_are_not_flagged():
    # slopes 100, 200, 500 (ratios 2, 2.5); into the fixed point 16400 (ratio 33, left out)
    chars = {"prox_restraint": _restraint([0, 0.1, 0.2, 0.3, 0.6], [0, 10, 30, 80, 5000])}
    assert stiffness_flags(chars) == []


def test_the_limit_is_a_strict_bound_on_the_ratio():
    # slopes 100 and 400 Nm/rad: ratio 4
    chars = {"distal_restraint": _restraint([0, 0.1, 0.2, 0.6], [0, 10, 50, 5000])}
    (flag,) = stiffness_flags(chars, limit=3.9)
    assert flag["ratio"] == pytest.approx(4.0) and (flag["segment"], flag["neighbour"]) == (1, 2)
    assert stiffness_flags(chars, limit=4.1) == []


def test_skin_tables_are_checked_in_their_own_units():
    # 1e7 Pa/m then 1e4 Pa over 0.014 m (7.1e5 Pa/m): ratio 14; the stiffer segment comes first
    skin = {"penetration_m": [0, 0.01, 0.024, 0.06], "stress_Pa": [0, 1e5, 1.1e5, 5e8]}
    (flag,) = stiffness_flags({"skin": skin})
    assert flag["unit"] == "Pa/m" and (flag["segment"], flag["neighbour"]) == (2, 1)
    assert flag["ratio"] == pytest.approx(1e7 / (1e4 / 0.014))
