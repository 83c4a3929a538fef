"""pedopt uncertainty: intervals, Sobol' pipeline, identifiability, resume, the command line.

The Sobol' estimator itself is checked against the analytic Ishigami indices and SALib in
test_sensitivity.py; here its use by the pipeline is checked on toys with known indices.
"""

from __future__ import annotations

import io
import math
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tomli_w
from conftest import make_quick_run
from scipy.stats import norm

from pedopt.corridors import load_corridor, synthetic_corridor, write_corridor
from pedopt.errors import RunInterrupted, UserError
from pedopt.injury import compute_injury
from pedopt.objectives import measured_moment, resample
from pedopt.optimise.driver import Progress as DriverProgress
from pedopt.optimise.driver import execute, start_run
from pedopt.optimise.evaluate import Evaluator
from pedopt.optimise.settings import load_settings, settings_from_dict
from pedopt.rundir import open_run
from pedopt.sim.simulate import simulate
from pedopt.study import load_study
from pedopt.uncertainty import files
from pedopt.uncertainty.calibrations import (
    Prefixed,
    band_fraction,
    calibrate,
    check_reusable,
    scatter_draws,
    seed_list,
    with_seed,
    write_scatter_corridors,
)
from pedopt.uncertainty.explore import reflect, walk
from pedopt.uncertainty.moments import InjuryMoments, weighted_quantiles
from pedopt.uncertainty.pipeline import Analysis, Progress, run_uncertainty
from pedopt.uncertainty.settings import risk_target_sd, uncertainty_settings
from pedopt.uncertainty.sobol import Region, SobolBudget, output_names, sobol_region
from pedopt.uncertainty.spread import Variables, identifiability, interval_text

REPO = Path(__file__).resolve().parent.parent
VARYING = ("wall_s", "run_dir")  # wall times and where a calibration lives may differ


@pytest.fixture(scope="module")
def quick_leg(tmp_path_factory) -> Path:
    """A finished quick leg run (not to be analysed in place: copy it first)."""
    return make_quick_run(tmp_path_factory.mktemp("unc"), "leg")


def _copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(files.FOLDER))
    return dst


def _silent() -> Progress:
    return Progress(False)


# --------------------------------------------------------------------------- small parts


def test_weighted_quantiles_match_numpy_hazen_and_drop_nan_and_zero_weights():
    rng = np.random.default_rng(3)
    v = rng.normal(size=101)
    q = [0.0, 0.05, 0.37, 0.5, 0.95, 1.0]
    assert np.allclose(weighted_quantiles(v, q), np.quantile(v, q, method="hazen"))
    w = np.ones(103)
    w[-1] = 0.0
    v2 = np.concatenate([v, [np.nan, 1e9]])
    assert np.allclose(weighted_quantiles(v2, q, w), np.quantile(v, q, method="hazen"))
    assert np.isnan(weighted_quantiles([np.nan], [0.5])).all()
    # an unequal weight shifts the median towards the heavy value
    assert weighted_quantiles([0.0, 1.0], [0.5], [1.0, 3.0])[0] > 0.5


def test_interval_text_is_the_readme_form():
    assert interval_text(265.4, 240.2, 290.6) == "265 Nm (5-95 %: 240-291)"
    assert interval_text(math.nan, 1, 2) == "not reached"


def test_risk_target_sd_is_the_stated_failure_moment_scatter():
    assert risk_target_sd("leg", 291.0, "sd") == pytest.approx(69.0)
    assert risk_target_sd("thigh", 382.0, "sd") == pytest.approx(103.0)
    assert risk_target_sd("leg", 291.0, "se") == pytest.approx(69.0 / math.sqrt(8))
    # scaled as a coefficient of variation when a risk curve puts the median elsewhere
    assert risk_target_sd("leg", 344.0, "sd") == pytest.approx(344.0 * 69.0 / 291.0)


def test_settings_refuse_bad_values_with_the_name_and_expected_form():
    with pytest.raises(ValueError, match="sobol_n_base = 100; expected a power of 2"):
        uncertainty_settings("quick", 1, sobol_n_base=100)
    with pytest.raises(ValueError, match="delta_f1 = -0.1"):
        uncertainty_settings("default", 1, delta_f1=-0.1)
    with pytest.raises(ValueError, match="profile = 'fast'"):
        uncertainty_settings("fast", 1)


def test_progress_prints_forced_lines_and_throttles_the_rest_off_a_terminal():
    out = io.StringIO()
    p = Progress(True, interval_s=3600, stream=out)
    p("first")  # periodic: the first line goes out
    p("second")  # within the interval: dropped
    p("stage done", force=True)
    lines = out.getvalue().splitlines()
    assert lines == ["pedopt uncertainty: first", "pedopt uncertainty: stage done"]
    quiet = io.StringIO()
    Progress(False, stream=quiet)("anything", force=True)
    assert quiet.getvalue() == ""


def test_seed_list_keeps_the_run_and_reused_seeds_and_refuses_duplicates():
    assert seed_list(7, [], 3) == [7, 8, 9]
    assert seed_list(7, [8, 20], 4) == [7, 8, 20, 9]
    assert seed_list(7, [], 1) == [7]
    with pytest.raises(UserError, match="seed 7"):
        seed_list(7, [7], 2)


def test_walk_stays_inside_the_set_explores_it_and_resumes_identically(tmp_path):
    # the set: a thin diagonal ridge |u0 - u1| < 0.05 in the unit square
    def inside(U):
        return np.abs(U[:, 0] - U[:, 1]) < 0.05

    starts = np.full((8, 2), 0.5)
    kept = walk(
        starts,
        inside,
        n_steps=200,
        step0=0.02,
        seed=1,
        checkpoint=tmp_path / "a.npz",
        progress=lambda m: None,
    )
    assert len(kept) > 100 and inside(kept).all()
    assert kept[:, 0].min() < 0.2 and kept[:, 0].max() > 0.8  # it travelled along the ridge

    class Stop(Exception):
        pass

    calls = {"n": 0}

    def interrupted(U):
        calls["n"] += 1
        if calls["n"] == 57:
            raise Stop
        return inside(U)

    ckpt = tmp_path / "b.npz"
    args = dict(n_steps=200, step0=0.02, seed=1, checkpoint=ckpt, progress=lambda m: None)
    with pytest.raises(Stop):
        walk(starts, interrupted, **args)
    resumed = walk(starts, inside, **args)
    assert np.array_equal(resumed, kept)
    assert np.array_equal(reflect(np.array([[-0.25, 1.25, 2.5]])), [[0.25, 0.75, 0.5]])


# --------------------------------------------------------------------------- Sobol' pipeline


def _toy(X):
    """f depends on x0 and x1 only; a second output is NaN where x2 > 0.8; a third never
    finite (a configuration that never reaches its target)."""
    f = X[:, 0] + 2 * X[:, 1] + 4 * X[:, 0] * X[:, 1]
    g = np.where(X[:, 2] > 0.8, np.nan, f)
    return np.column_stack([f, g, np.full(len(X), np.nan)])


def _toy_truth():
    # f = a u0 + b u1 + c u0 u1 on [0, 1]^2: V0 = (a + c/2)^2 / 12, V1 = (b + c/2)^2 / 12,
    # V01 = c^2 / 144
    v0, v1, v01 = 9 / 12, 16 / 12, 16 / 144
    var = v0 + v1 + v01
    S1 = np.array([v0, v1, 0, 0, 0, 0]) / var
    ST = np.array([v0 + v01, v1 + v01, 0, 0, 0, 0]) / var
    return S1, ST


def _region_frame(tmp_path, method, seed=0):
    d = 6
    return sobol_region(
        Region("bounds", np.zeros(d), np.ones(d), seed),
        _toy,
        ["f", "g", "never"],
        [f"x{i}" for i in range(d)],
        SobolBudget(
            method=method,
            n_base=1024,
            n_train=96,
            surrogate_n_base=1024,
            n_bootstrap=200,
            confidence=0.99,
            block_rows=1000,
        ),
        simulations_per_design=2,
        checkpoint=tmp_path / f"{method}-{seed}.npz",
        progress=lambda m: None,
    )


def test_sobol_pipeline_finds_the_two_influential_variables_of_a_toy(tmp_path):
    frame = _region_frame(tmp_path, "simulator")
    S1, ST = _toy_truth()
    f = frame[frame["output"] == "f"].set_index("parameter")
    for key, truth in (("S1", S1), ("ST", ST)):
        est = f[key].to_numpy()
        assert np.allclose(est, truth, atol=0.03), (key, est, truth)
        # the exact value lies inside the (99 %) bootstrap interval for the two that matter
        assert (f[f"{key}_low"].to_numpy()[:2] <= truth[:2]).all()
        assert (truth[:2] <= f[f"{key}_high"].to_numpy()[:2]).all()
    assert (f["ST"].to_numpy()[2:] < 1e-12).all()  # exactly no effect: AB_i = A there
    first = f.iloc[0]
    assert first["n_designs_simulated"] == 1024 * 8 and first["n_simulations"] == 2 * 1024 * 8
    assert first["method"] == "simulator" and np.isnan(first["q2"])
    # base rows with a NaN output are dropped for that output only, and counted
    g = frame[frame["output"] == "g"].iloc[0]
    assert g["n_dropped"] > 0 and g["n_used"] + g["n_dropped"] == 1024
    assert f.iloc[0]["n_dropped"] == 0
    never = frame[frame["output"] == "never"]
    assert never["ST"].isna().all() and "not estimated" in never["note"].iloc[0]
    # another seed draws other points
    other = _region_frame(tmp_path, "simulator", seed=1)
    assert not np.allclose(other["S1"].to_numpy()[:6], f["S1"].to_numpy())


def test_sobol_pipeline_on_the_kriging_surrogate_reports_its_q2(tmp_path):
    frame = _region_frame(tmp_path, "surrogate")
    S1, ST = _toy_truth()
    f = frame[frame["output"] == "f"].set_index("parameter")
    assert f["q2"].iloc[0] > 0.99
    assert f["n_designs_simulated"].iloc[0] == 96
    assert np.allclose(f["S1"].to_numpy(), S1, atol=0.05)
    assert np.allclose(f["ST"].to_numpy(), ST, atol=0.05)
    assert "Kriging surrogate trained on 96" in f["note"].iloc[0]


def test_sobol_block_checkpoint_resumes_to_the_same_indices(tmp_path):
    calls = {"n": 0}

    def interrupted(X):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return _toy(X)

    budget = SobolBudget(
        method="simulator",
        n_base=256,
        n_train=16,
        surrogate_n_base=16,
        n_bootstrap=50,
        confidence=0.95,
        block_rows=300,
    )
    kwargs = dict(
        simulations_per_design=1,
        checkpoint=tmp_path / "b.npz",
        progress=lambda m: None,
    )
    region = Region("bounds", np.zeros(6), np.ones(6), 4)
    names = [f"x{i}" for i in range(6)]
    with pytest.raises(KeyboardInterrupt):
        sobol_region(region, interrupted, ["f", "g", "never"], names, budget, **kwargs)
    seen = []

    def counting(X):
        seen.append(len(X))
        return _toy(X)

    resumed = sobol_region(region, counting, ["f", "g", "never"], names, budget, **kwargs)
    assert sum(seen) == 256 * 8 - 600  # two blocks of 300 were kept
    kwargs["checkpoint"] = tmp_path / "fresh.npz"
    fresh = sobol_region(region, _toy, ["f", "g", "never"], names, budget, **kwargs)
    pd.testing.assert_frame_equal(resumed.drop(columns="wall_s"), fresh.drop(columns="wall_s"))


def _toy_sobol_tables():
    rows = []
    for region in ("bounds", "neighbourhood"):
        for output in ("f1", "a_nrms", "b_nrms"):
            for name in ("x0", "x1", "x2"):
                st = {"x0": 0.6, "x1": 0.3, "x2": 0.001}[name] if output == "a_nrms" else 0.0
                rows.append(
                    {
                        "region": region,
                        "output": output,
                        "parameter": name,
                        "ST": st,
                        "ST_low": st * 0.8,
                    }
                )
    return pd.DataFrame(rows)


def test_identifiability_needs_a_large_local_index_and_a_narrow_near_optimal_spread():
    rng = np.random.default_rng(0)
    lower, upper = np.zeros(3), np.full(3, 10.0)
    # x0 narrow, x1 wide (compensated), x2 narrow but without effect
    near = np.column_stack(
        [5 + 0.2 * rng.normal(size=50), rng.uniform(0, 10, 50), 3 + 0.1 * rng.normal(size=50)]
    )
    truth = np.array([5.1, 8.0, 3.0])
    table = identifiability(
        Variables(["x0", "x1", "x2"], ["rad", "Nm", "Nms"], lower, upper),
        near[0],
        _toy_sobol_tables(),
        near,
        near[:3],
        ["a", "b"],
        st_threshold=0.05,
        spread_threshold=0.25,
        truth=truth,
    )
    assert list(table["identified"]) == ["yes", "no", "no"]
    assert table.loc[0, "st_local_configuration"] == "a"
    assert "near-optimal set spans" in table.loc[1, "reason"]
    assert "total index 0.001 < 0.05" in table.loc[2, "reason"]
    assert table.loc[0, "truth_unit"] == pytest.approx(0.51)
    assert bool(table.loc[0, "truth_in_near_range"])
    few = identifiability(
        Variables(["x0", "x1", "x2"], ["rad", "Nm", "Nms"], lower, upper),
        near[0],
        _toy_sobol_tables(),
        near[:4],
        near[:3],
        ["a", "b"],
        st_threshold=0.05,
        spread_threshold=0.25,
    )
    assert set(few["identified"]) == {"undetermined"}


class _FakeFits:
    """Stands in for the evaluator: NRMS of configuration k depends on variable k + 2 only."""

    def __init__(self, run):
        self.space = run.study.space
        self.configurations = run.study.configurations

    def unit(self, X):
        return (np.asarray(X) - self.space.lower) / (self.space.upper - self.space.lower)

    def evaluate(self, X):
        U = self.unit(X)
        nrms = {f"{c}_nrms": 0.1 + U[:, k + 2] for k, c in enumerate(self.configurations)}
        metrics = pd.DataFrame(nrms)
        f1 = metrics.to_numpy().mean(axis=1)
        return np.column_stack([f1, np.zeros(len(X))]), metrics

    def moments(self, X, targets=None):
        # injury moment of configuration k depends on variable k + 10 only (the last never
        # reaches its target, NaN)
        U = self.unit(X)
        out = np.column_stack([100 + 50 * U[:, k + 10] for k in range(len(self.configurations))])
        out[:, -1] = np.nan
        return out

    def close(self):
        pass


def test_the_pipelines_sobol_tables_name_each_output_after_what_it_depends_on(quick_leg, tmp_path):
    run = open_run(_copy_run(quick_leg, tmp_path / "leg"))
    analysis = Analysis(run, uncertainty_settings("quick", 3, sobol_n_base=256), progress=_silent())
    analysis.open(resume=False)
    fake = _FakeFits(run)
    analysis.evaluator = fake
    analysis.injury = fake
    analysis.stage_sobol_bounds()
    table = pd.read_csv(analysis.ckpt / "sobol_bounds.csv")
    names = list(run.study.space.names)
    assert set(table["output"]) == set(output_names(run.study.configurations))
    for k, c in enumerate(run.study.configurations):
        for output, var in ((f"{c}_nrms", k + 2), (f"{c}_injury_Nm", k + 10)):
            rows = table[table["output"] == output].set_index("parameter")
            if output.endswith("_Nm") and k == len(run.study.configurations) - 1:
                assert rows["ST"].isna().all()  # never reached: no indices, said so
                continue
            assert rows["ST"].idxmax() == names[var], output
            # one variable, no interaction: S1 = ST. Their value is 1 - the correlation of
            # the A and B columns of that variable, which for some column pairs of a
            # 256-point Sobol' sequence is far from 0 (0.19 for mid_angle_3 here), so the
            # value itself is only bounded
            one = rows.loc[names[var]]
            assert one["S1"] == pytest.approx(one["ST"], abs=1e-4) and one["ST"] > 0.7, output
            others = rows.drop(index=names[var])["ST"]
            assert (others.abs() < 1e-6).all(), output  # round-off of the unit scaling
    f1 = table[table["output"] == "f1"].set_index("parameter")["ST"]
    assert np.allclose(f1.iloc[2:5], 1 / 3, atol=0.03)  # the mean of three NRMS


# --------------------------------------------------------------------------- injury moments


def test_injury_moments_match_pedopt_injury_and_take_a_target_per_design(quick_leg):
    run = open_run(quick_leg)
    evaluator = Evaluator(
        run.study,
        run.settings.objectives,
        {n: run.sim_options(n) for n in run.study.configurations},
    )
    moments = InjuryMoments(run, evaluator)
    reference = compute_injury(run, "all").frame
    rows, X = run.designs("all")
    M = moments.moments(X)
    for j, name in enumerate(run.study.configurations):
        expected = reference[reference["configuration"] == name].set_index("eval")
        expected = expected.loc[rows["eval"], "injury_moment_Nm"].to_numpy()
        assert np.allclose(M[:, j], expected, rtol=1e-12, equal_nan=True)
    # per-design targets: each row as if simulated alone at its own target
    name = run.study.configurations[1]
    targets = moments.nominal[name] * np.linspace(0.8, 1.2, len(X))
    batched = moments.moments(X, {name: targets})[:, 1]
    last = len(X) - 1
    alone = [moments.moments(X[i : i + 1], {name: targets[i : i + 1]})[0, 1] for i in (0, last)]
    assert batched[0] == alone[0] and batched[-1] == alone[1]
    assert batched[-1] != M[-1, 1]  # the target matters
    with pytest.raises(ValueError, match="expected"):
        moments.moments(X, {name: targets[:2]})


@pytest.mark.parametrize("backend", [{"jobs": 2}, {"scheduler": "local:2"}])
def test_injury_moments_are_bitwise_the_same_on_every_backend(quick_leg, backend):
    if "scheduler" in backend:
        pytest.importorskip("distributed")
    run = open_run(quick_leg)
    options = {n: run.sim_options(n) for n in run.study.configurations}
    X = run.designs("all")[1]
    X = np.concatenate([X] * 6)
    serial = InjuryMoments(run, Evaluator(run.study, run.settings.objectives, options))
    parallel_eval = Evaluator(run.study, run.settings.objectives, options, **backend)
    try:
        parallel = InjuryMoments(run, parallel_eval)
        assert np.array_equal(parallel.moments(X), serial.moments(X), equal_nan=True)
        assert not parallel.backend.in_process
    finally:
        parallel_eval.close()


# --------------------------------------------------------------------------- corridors


def test_scatter_draws_are_the_band_edges_or_curves_with_the_stated_correlation(tmp_path):
    study = load_study("leg")
    edges = scatter_draws(study, "edges", 0, 0.25, 0)
    c = study.corridors["leg_mid_span"]
    assert np.array_equal(edges["upper"]["leg_mid_span"], c.upper)
    assert np.array_equal(edges["lower"]["leg_mid_span"], c.lower)
    assert scatter_draws(study, "none", 4, 0.25, 0) == {}
    draws = scatter_draws(study, "sampled", 400, 0.25, 1)
    half = (c.upper - c.lower) / 2
    i, j = len(c.x) // 2, len(c.x) // 2 + 10
    z = np.array([(d["leg_mid_span"] - c.mean)[[i, j]] / half[[i, j]] for d in draws.values()])
    assert np.std(z[:, 0]) == pytest.approx(1.0, abs=0.12)  # unit SD = the band's half-width
    t = (c.x[j] - c.x[i]) / (c.x[-1] - c.x[0])
    assert np.corrcoef(z.T)[0, 1] == pytest.approx(np.exp(-0.5 * (t / 0.25) ** 2), abs=0.1)
    folder = write_scatter_corridors(study, edges["upper"], tmp_path / "upper")
    back = load_corridor(folder / "leg_mid_span.csv")
    assert back.provenance == "synthetic"
    assert np.allclose(back.mean, c.upper)
    assert back.risk50_moment_Nm == c.risk50_moment_Nm
    assert band_fraction(c) == pytest.approx(69.0 / 291.0, rel=0.02)


def test_reuse_refuses_a_run_of_another_problem(quick_leg, tmp_path):
    run = open_run(quick_leg)
    other = _copy_run(quick_leg, tmp_path / "other")
    config = tomllib.loads((other / "config.toml").read_text())
    config["settings"]["nsga2"]["pop_size"] += 2
    (other / "config.toml").write_text(tomli_w.dumps(config))
    with pytest.raises(UserError, match="another problem.*settings.nsga2.pop_size"):
        check_reusable(run, other)
    config["settings"]["nsga2"]["pop_size"] -= 2
    config["settings"]["seed"] = 99
    (other / "config.toml").write_text(tomli_w.dumps(config))
    assert check_reusable(run, other) == 99  # another seed is what --reuse is for
    with pytest.raises(UserError, match="not a finished pedopt run"):
        check_reusable(run, tmp_path)


def test_seed_calibrations_of_a_study_run_use_its_study(tmp_path):
    """A run of another study than the segment's (here the skin-damping variant) is
    calibrated again with its own study: the seed runs had used the shipped one."""
    table = load_settings("quick").to_dict()
    table.pop("profile")
    table["doe"] |= {"n_initial": 8, "batch_size": 4, "budget": 8}
    table["nsga2"] |= {"pop_size": 8, "n_offsprings": 8}
    table["termination"] |= {"max_generations": 2, "max_evaluations": 40}
    settings = settings_from_dict(table, "tiny", "test")
    study = REPO / "configs" / "studies" / "thigh_skin_damping.toml"
    execute(start_run(study, settings, out_dir=tmp_path / "run", progress=DriverProgress(False)))
    run = open_run(tmp_path / "run")
    seed_run = calibrate(
        run,
        with_seed(run.settings, run.settings.seed + 1),
        tmp_path / "seed",
        corridor_dir=run.config["corridor_dir"],
        corridors_changed=False,
        jobs=1,
        scheduler=None,
        progress=Prefixed(lambda message: None, ""),
    )
    config = tomllib.loads((seed_run / "config.toml").read_text())
    assert config["study"] == run.config["study"] == str(study)
    assert "skin_damping" in config["variables"]
    assert config["settings"]["seed"] == run.settings.seed + 1


# --------------------------------------------------------------------------- whole analyses


def _tables(folder: Path) -> dict[str, pd.DataFrame]:
    out = {}
    for name in files.TABLES:
        frame = pd.read_csv(folder / name)
        out[name] = frame.drop(columns=[c for c in VARYING if c in frame.columns])
    return out


@pytest.fixture(scope="module")
def cli_quick(quick_leg, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """`pedopt uncertainty RUN --profile quick` on a copy of the quick run."""
    run_dir = _copy_run(quick_leg, tmp_path_factory.mktemp("cli") / "leg")
    proc = subprocess.run(
        [sys.executable, "-m", "pedopt", "uncertainty", str(run_dir), "--profile", "quick"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=600,
    )
    return run_dir, proc


@pytest.mark.slow  # a whole quick analysis on the command line (a minute)
def test_quick_profile_writes_every_output(cli_quick):
    """Speed is pedopt bench's business; this checks what the command writes."""
    run_dir, proc = cli_quick
    assert proc.returncode == 0, proc.stderr[-3000:]
    folder = run_dir / files.FOLDER
    missing = [n for n in files.OUTPUTS if not (folder / n).is_file()]
    assert not missing, missing
    spread = pd.read_csv(folder / files.INJURY_SPREAD)
    configs = ["leg_proximal_third", "leg_mid_span", "leg_distal_third"]
    assert set(spread["source"]) == set(files.SOURCES)
    assert set(spread["configuration"]) == set(configs) and len(spread) == 3 * len(files.SOURCES)
    assert (spread["q05_Nm"] <= spread["q50_Nm"] + 1e-9).all()
    assert (spread["q50_Nm"] <= spread["q95_Nm"] + 1e-9).all()
    sel = spread.drop_duplicates("configuration").set_index("configuration")["selected_Nm"]
    reference = compute_injury(open_run(run_dir), "selected").frame.set_index("configuration")
    for name in configs:
        assert sel[name] == pytest.approx(reference.loc[name, "injury_moment_Nm"], rel=1e-12)
    sobol = pd.read_csv(folder / files.SOBOL)
    assert set(sobol["region"]) == {"bounds", "neighbourhood"}
    assert len(sobol) == 2 * 7 * 29  # regions x (f1, 3 NRMS, 3 injury) x variables
    assert (sobol["n_simulations"] > 0).all() and (sobol["wall_s"] > 0).all()
    seeds = pd.read_csv(folder / files.SEEDS)
    assert list(seeds["seed"]) == [7, 8, 9] and list(seeds["origin"])[0] == "analysed run"
    risk = pd.read_csv(folder / files.RISK_TARGET)
    for name in configs:
        rows = risk[risk["configuration"] == name]
        assert list(rows["probability"]) == pytest.approx([0.1, 0.3, 0.5, 0.7, 0.9])
        sd = rows["nominal_Nm"] * 69.0 / 291.0  # the stated assumption, leg
        expected = rows["nominal_Nm"] + sd * norm.ppf(rows["probability"])
        assert np.allclose(rows["target_Nm"], expected)
        assert rows["injury_Nm"].iloc[2] == sel[name]  # the median target is the nominal one
        assert rows["injury_Nm"].is_monotonic_increasing
    for name in ("combined.csv", "calibration.csv"):
        weights = pd.read_csv(folder / files.CHECKPOINT / name)["weight"]
        assert weights.sum() == pytest.approx(1.0)
    ident = pd.read_csv(folder / files.IDENTIFIABILITY)
    assert len(ident) == 29 and set(ident["identified"]) <= {"yes", "no", "undetermined"}
    html = (run_dir / "report.html").read_text()
    assert "Uncertainty of the injury criteria" in html and "Identifiability" in html
    assert html.count("data:image/png;base64") >= 7
    assert "5-95 %:" in proc.stdout and "identified by the corridors" in proc.stdout
    assert "stage 1/8" in proc.stderr  # progress lines also off a terminal


@pytest.mark.slow  # a whole quick analysis on the command line (a minute)
def test_an_interrupted_analysis_resumes_to_the_same_tables(cli_quick, quick_leg, tmp_path):
    """Killed inside the walk, inside a Sobol' region, inside a seed calibration and after a
    stage; resumed each time; the tables equal the uninterrupted command line's (which also
    shows the analysis is deterministic, and that the block size does not matter)."""
    run_dir = _copy_run(quick_leg, tmp_path / "leg")
    triggers = [
        "near-optimal walk: step 10/",
        "Sobol neighbourhood (simulator): 256/",
        "seed 8: NSGA-II generation 2 of",
    ]
    fired: list[str] = []

    def progress(message, force=False):
        for t in triggers:
            if t in message and t not in fired:
                fired.append(t)
                raise KeyboardInterrupt(t)

    def on_stage(stage):
        if stage == "corridor_scatter" and stage not in fired:
            fired.append(stage)
            raise KeyboardInterrupt(stage)

    settings = uncertainty_settings("quick", 7, block_rows=256)
    attempts = 0
    while True:
        attempts += 1
        try:
            run_uncertainty(
                run_dir,
                settings,
                resume=attempts > 1,
                progress=progress,
                on_stage=on_stage,
            )
            break
        except (KeyboardInterrupt, RunInterrupted):
            assert attempts < 10
    assert fired == [*triggers, "corridor_scatter"] and attempts == 5
    got = _tables(run_dir / files.FOLDER)
    want = _tables(cli_quick[0] / files.FOLDER)
    for name in files.TABLES:
        pd.testing.assert_frame_equal(got[name], want[name], check_exact=True, obj=name)


@pytest.mark.slow  # a whole quick analysis on the command line (a minute)
def test_existing_analysis_needs_resume_and_the_same_settings(cli_quick):
    run_dir = cli_quick[0]
    with pytest.raises(FileExistsError, match="pass --resume"):
        run_uncertainty(run_dir, uncertainty_settings("quick", 7), progress=_silent())
    with pytest.raises(UserError, match="the analysis changed: settings.seeds"):
        run_uncertainty(
            run_dir, uncertainty_settings("quick", 7, seeds=2), resume=True, progress=_silent()
        )


def test_command_line_bad_input_is_one_line_and_status_2(quick_leg, tmp_path):
    cases = [
        ([str(tmp_path / "nothing")], "not a pedopt run directory"),
        ([str(quick_leg), "--delta-f1", "-1"], "delta_f1 = -1.0"),
        ([str(quick_leg), "--sobol-n-base", "100"], "power of 2"),
        ([str(quick_leg), "--reuse", str(tmp_path)], "not a finished pedopt run"),
        ([str(quick_leg), "--jobs", "0"], "jobs = 0"),
    ]
    for argv, text in cases:
        proc = subprocess.run(
            [sys.executable, "-m", "pedopt", "uncertainty", *argv],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=120,
        )
        assert proc.returncode == 2, (argv, proc.stderr)
        errors = [line for line in proc.stderr.splitlines() if line.startswith("pedopt: error")]
        assert len(errors) == 1 and text in errors[0], (argv, proc.stderr)
    assert not (quick_leg / files.FOLDER).exists()


# --------------------------------------------------------------------------- known truth


def _synthetic_thigh(root: Path) -> tuple[Path, np.ndarray]:
    """test_recovery's case: corridors simulated from the centre of the thigh's bounds,
    calibrated with the default DOE and population (20 generations here)."""
    table = load_settings("default").to_dict()
    table.pop("profile")
    table["termination"].update(max_generations=20, max_evaluations=8000)
    settings = settings_from_dict(table, "recovery", "test_uncertainty")
    study = load_study("thigh")
    truth = study.space.midpoint()
    corridor_dir = root / "synthetic"
    for name, rig in study.rigs.items():
        c = study.corridors[name]
        res = simulate(
            rig,
            study.space.decode(truth),
            study.sim_options(name, output_interval=settings.output_interval_s),
        )
        moment = measured_moment(res, settings.objectives.moment_filter_cfc)
        curve = resample(np.nanmax(res.deflection, axis=0), moment, c.deflection_m)[0]
        write_corridor(synthetic_corridor(name, c.deflection_mm, curve, template=c), corridor_dir)
    run = start_run(
        "thigh",
        settings,
        out_dir=root / "run",
        corridor_dir=corridor_dir,
        progress=DriverProgress(False),
    )
    execute(run)
    pd.DataFrame(truth, columns=study.space.names).to_csv(root / "truth.csv", index=False)
    return run.dir, truth[0]


@pytest.fixture(scope="module")
def synthetic_thigh_analysis(tmp_path_factory):
    """The synthetic thigh (known truth) analysed: the result, the truth's injury moments,
    the settings and a one-line-per-configuration report."""
    tmp_path = tmp_path_factory.mktemp("synthetic_thigh")
    run_dir, truth = _synthetic_thigh(tmp_path)
    settings = uncertainty_settings(
        "quick", 11, seeds=1, corridor_scatter="none", walk_chains=64, walk_steps=60
    )
    result = run_uncertainty(run_dir, settings, truth=tmp_path / "truth.csv", progress=_silent())
    run = open_run(run_dir)
    evaluator = Evaluator(
        run.study,
        run.settings.objectives,
        {n: run.sim_options(n) for n in run.study.configurations},
    )
    truth_moments = InjuryMoments(run, evaluator).moments(truth[None, :])[0]
    spread = result.injury_spread.set_index(["source", "configuration"])
    report = []
    for j, name in enumerate(run.study.configurations):
        near = spread.loc[("near_optimal", name)]
        walked = spread.loc[("near_optimal_walk", name)]
        report.append(
            f"{name}: truth {truth_moments[j]:.1f} Nm, near-optimal {near['min_Nm']:.1f}-"
            f"{near['max_Nm']:.1f}, walk 5-95 % {walked['q05_Nm']:.1f}-{walked['q95_Nm']:.1f}"
        )
    print("\n".join(report))
    return result, run, truth_moments, settings, report


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="measured miss (docs/uncertainty.md): at the thigh's distal third the truth's "
    "injury moment, 241.1 Nm, lies 3 Nm below the walked near-optimal set's 5-95 % interval "
    "(244.2-253.4 Nm; numerics version 3; under version 2 241.3 against 247.1-256.6 Nm): "
    "the walks explore the basin the search found, and the truth's lies beside it",
)
def test_synthetic_thigh_truth_inside_the_near_optimal_intervals(synthetic_thigh_analysis):
    result, run, truth_moments, _, report = synthetic_thigh_analysis
    spread = result.injury_spread.set_index(["source", "configuration"])
    for j, name in enumerate(run.study.configurations):
        walked = spread.loc[("near_optimal_walk", name)]
        # the explored near-optimal set's 5-95 % interval should hold the truth; the
        # evaluated set alone need not (NSGA-II's population collapses onto one basin)
        assert walked["q05_Nm"] <= truth_moments[j] <= walked["q95_Nm"], report


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="measured miss (docs/uncertainty.md): of the 6 variables called identified "
    "(prox_angle_1, mid_angle_1, mid_moment_1, mid_damping, distal_damping, "
    "skin_penetration_1) only mid_damping has the truth inside its near-optimal range "
    "(numerics version 3; it failed under version 2 too): the verdict is local, the "
    "spread of the basin the search found, as in the population's (docs/per-specimen.md)",
)
def test_synthetic_thigh_identified_variables_hold_the_truth(synthetic_thigh_analysis):
    result, _, _, settings, _ = synthetic_thigh_analysis
    ident = result.identifiability
    print(ident[["variable", "identified", "st_local_max", "near_spread", "selected_error"]])
    yes = ident[ident["identified"] == "yes"]
    # not vacuous: the mid damping, which test_recovery shows recovered, is called identified
    assert "mid_damping" in set(yes["variable"]), ident
    # checked against the truth: every variable called identified has the truth inside its
    # near-optimal range and the selected design within the spread threshold of it
    assert yes["truth_in_near_range"].astype(bool).all(), yes
    assert (yes["selected_error"] <= settings.spread_threshold).all(), yes


def test_a_segment_without_a_stated_risk_scatter_is_refused_before_any_work():
    from pedopt.uncertainty.settings import check_segment

    check_segment("leg")
    check_segment("thigh")
    with pytest.raises(UserError, match="segment 'femur' has no stated failure-moment scatter"):
        check_segment("femur")


@pytest.mark.slow  # two interrupted analyses (about 40 s)
@pytest.mark.parametrize("where", ["stage 4/8", "seed 2/3"])
def test_ctrl_c_ends_in_one_line_with_the_resume_command(quick_leg, tmp_path, where):
    """A real SIGINT, in a stage of the analysis and inside a seed calibration."""
    import signal

    run_dir = _copy_run(quick_leg, tmp_path / "leg")
    proc = subprocess.Popen(
        [sys.executable, "-m", "pedopt", "uncertainty", str(run_dir), "--profile", "quick"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        # a shell's background job ignores SIGINT; the test wants the terminal's default
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if where in line:
            time.sleep(0.5)
            proc.send_signal(signal.SIGINT)
            break
    err = "".join(lines) + proc.stderr.read()
    assert proc.wait(timeout=120) == 130, err
    last = err.strip().splitlines()[-1]
    assert last == (
        "pedopt: interrupted; the analysis's checkpoints are safe; resume with: "
        f"pedopt uncertainty {run_dir} --resume"
    ) or (
        last.startswith("pedopt: interrupted after ")
        and last.endswith(f"resume with: pedopt uncertainty {run_dir} --resume")
    ), err
    assert "Traceback" not in err
