"""Benchmarks: simulator throughput, the paper's budget, a profile and calibration timings.

Figures are medians of repeated runs, and ratios (batch speed-up, --jobs scaling,
the speed-up over the previous kernel) come from runs interleaved in the same
session, because this machine is shared and noisy. The previous kernel is the package
``benchmarks/kernel_v2/``, a frozen copy of the compiled engine of numerics version 2,
run on the same problems at its own 1e-5 s step, so a ratio is of times to the same
travel, each kernel at its step. It is not part of the installed package: outside a
checkout of the repository the bench times the current kernel alone and says so.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import json
import os
import platform
import statistics
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from pedopt.config import repo_root
from pedopt.io import atomic_write_json
from pedopt.numerics import NUMERICS_VERSION
from pedopt.sim.simulate import allocate, prepare, simulate
from pedopt.sim.types import SimOptions
from pedopt.study import load_study

BATCH_SIZES = (1, 64, 256, 1024)
SHIPPED = (
    "leg_proximal_third",
    "leg_mid_span",
    "leg_distal_third",
    "thigh_distal_third",
    "thigh_mid_span",
)
PREVIOUS_KERNEL = (
    "`benchmarks/kernel_v2/` (the compiled engine of numerics version 2, semi-implicit "
    "Euler at dt = 1e-5 s, frozen)"
)
PREVIOUS_KERNEL_DIR = repo_root() / "benchmarks" / "kernel_v2"
PREVIOUS_DT_S = 1e-5
"""The previous kernel's own step (the default of numerics version 2), whatever the
current default is."""
PREVIOUS_KERNEL_ERROR = (
    "0.03-0.05 % of peak at the shipped configurations' 1.5 m/s on the Table 4 design, and "
    "over random designs a median of 0.03-0.05 % and a largest of 0.08-0.86 % (RMS against "
    "converged references; tests/data/accuracy_numerics2.csv, tools/step_sweep.py, "
    "docs/notes/numerics-versions.md)"
)
"""The previous kernel's own step error, for reading the difference column."""
_PREVIOUS_PACKAGE = "pedopt_benchmarks_kernel_v2"  # not a pedopt module: it is not shipped
TARGETS = {
    "designs_per_s": 3000.0,
    "one_design_s": 1.5e-3,
    "paper_budget_s": 7.0,
    "calibration_s": 30.0,
    "uncertainty_s": 300.0,
}
"""Issue 24's speed targets (section 3); the impact model's are its record's (issue 21)."""


def bench_cases(configuration: str, every: bool) -> list[tuple[str, str]]:
    """(study, configuration) pairs to bench: one shipped configuration, or all of them and
    every configuration of the example studies (``examples/*/study.toml``)."""
    if not every:
        return [(configuration.split("_", 1)[0], configuration)]
    cases = [(name.split("_", 1)[0], name) for name in SHIPPED]
    for path in sorted((repo_root() / "examples").glob("*/study.toml")):
        study = _bench_study(str(path))
        cases += [(str(path), name) for name in study.configurations]
    return cases


def _bench_study(ref: str) -> Any:
    """A shipped segment, or an example study with the corridors it ships beside it."""
    own = Path(ref).parent / "corridors"
    if ref in ("leg", "thigh") or not own.is_dir():
        return load_study(ref)
    return load_study(ref, corridor_dir=own)


def _designs(space: Any, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return space.lower + rng.random((n, space.n_var)) * (space.upper - space.lower)


def has_previous_kernel() -> bool:
    """True when the checkout holds the frozen previous kernel (an installed package does not)."""
    return (PREVIOUS_KERNEL_DIR / "kernel.py").is_file()


def _previous_kernel() -> ModuleType:
    """The frozen package's driver (its ``kernel`` module), imported by path once."""
    name = f"{_PREVIOUS_PACKAGE}.kernel"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            _PREVIOUS_PACKAGE,
            PREVIOUS_KERNEL_DIR / "__init__.py",
            submodule_search_locations=[str(PREVIOUS_KERNEL_DIR)],
        )
        package = importlib.util.module_from_spec(spec)
        sys.modules[_PREVIOUS_PACKAGE] = package
        spec.loader.exec_module(package)
    return importlib.import_module(name)


def previous_options(options: SimOptions) -> SimOptions:
    """The same problem at the previous kernel's own step, sampled at a whole number of it.

    The output interval is the current one rounded down to whole steps of
    :data:`PREVIOUS_DT_S` (never coarser, as ``output_interval_for`` rounds), so where that
    step divides it the two kernels sample the same times.
    """
    every = max(int(np.floor(options.output_interval / PREVIOUS_DT_S + 1e-9)), 1)
    return dataclasses.replace(options, dt=PREVIOUS_DT_S, output_interval=every * PREVIOUS_DT_S)


def simulate_previous(rig: Any, chars: Any, options: SimOptions) -> Any:
    """The previous kernel on the problem ``simulate`` would solve with ``options``, at the
    previous kernel's own step (:func:`previous_options`), as simulate ran it."""
    problem = prepare(rig, chars, previous_options(options))
    res = _previous_kernel().run(problem, allocate(problem, filled=False))
    res.force_channel = rig.spec.force_channel
    return res


def moment_rms_difference_pct(current: Any, previous: Any) -> np.ndarray:
    """Per design: RMS of current - previous segment moment, in % of the previous peak |moment|.

    Taken over the previous kernel's samples. Where the two results sample different times
    the current moment is interpolated (linearly, in deflection, which grows with time on
    the bench's constant-speed rigs) to the previous kernel's deflections; samples outside
    the current curve's deflections, or NaN in either, are left out. A design with no
    sample in common (or a zero peak) gives inf.
    """
    same = np.array_equal(current.time, previous.time)
    out = np.empty(previous.moment.shape[0])
    for i, (d_old, m_old) in enumerate(zip(previous.deflection, previous.moment, strict=True)):
        if same:
            m_new = current.moment[i]
        else:
            d_new, m_cur = current.deflection[i], current.moment[i]
            keep = np.isfinite(d_new) & np.isfinite(m_cur)
            m_new = (
                np.interp(d_old, d_new[keep], m_cur[keep], left=np.nan, right=np.nan)
                if keep.any()
                else np.full_like(m_old, np.nan)
            )
        known = np.isfinite(d_old) & np.isfinite(m_old)
        ok = known & np.isfinite(m_new)
        # the scale is the previous curve's own peak, wherever the current one ends
        peak = float(np.max(np.abs(m_old[known]))) if known.any() else 0.0
        if peak == 0.0 or not ok.any():
            out[i] = np.inf
            continue
        err = m_new[ok] - m_old[ok]
        out[i] = 100.0 * float(np.sqrt(np.mean(err * err))) / peak
    return out


def _check(res: Any) -> None:
    if not np.all(res.status == 0):
        raise RuntimeError(f"benchmark designs failed: status {np.bincount(res.status)}")


def simulator_throughput(
    configuration: str = "leg_mid_span",
    batch_sizes: tuple[int, ...] = BATCH_SIZES,
    repeats: int = 3,
    engine: str = "auto",
    dt: float | None = None,
    *,
    study: str | None = None,
    previous: bool = False,
) -> dict[str, Any]:
    """Median design-simulations per second for each batch size, to the corridor's end.

    ``dt`` is the step (default: the study's options' own). All batch sizes are timed in
    interleaved rounds so machine noise hits them alike; the speed-up is each batch's
    per-design throughput over batch 1's, same run. With ``previous`` (and a checkout that
    has it: :func:`has_previous_kernel`) the previous kernel runs each batch right after
    the current one, at its own step (:func:`simulate_previous`), and each row also holds
    its median and the ratio of the two; the moment curves of both on the largest batch
    are compared (:func:`moment_rms_difference_pct`). ``study`` is a shipped segment or a
    study file (default: the configuration's segment).
    """
    study_ref = study or configuration.split("_", 1)[0]
    s = _bench_study(study_ref)
    rig = s.rigs[configuration]
    step = {} if dt is None else {"dt": dt}
    options = s.sim_options(configuration, engine=engine, **step)
    previous = previous and engine != "numpy"
    if previous and not has_previous_kernel():
        print(f"no previous kernel at {PREVIOUS_KERNEL_DIR} (it is in the repository only):")
        print("  timing the current kernel alone, with no same-run ratio")
        previous = False
    chars = {n: s.space.decode(_designs(s.space, n, seed=n)) for n in batch_sizes}
    simulate(rig, chars[batch_sizes[0]], options)  # compile / warm caches
    if previous:
        simulate_previous(rig, chars[batch_sizes[0]], options)
    times: dict[int, list[float]] = {n: [] for n in batch_sizes}
    before: dict[int, list[float]] = {n: [] for n in batch_sizes}
    for _ in range(repeats):
        for n in batch_sizes:
            t0 = time.perf_counter()
            res = simulate(rig, chars[n], options)
            times[n].append(time.perf_counter() - t0)
            _check(res)
            if previous:
                t0 = time.perf_counter()
                old = simulate_previous(rig, chars[n], options)
                before[n].append(time.perf_counter() - t0)
                _check(old)
    steps = prepare(rig, chars[batch_sizes[0]], options).n_steps
    rows = []
    base = None
    for n in batch_sizes:
        med = statistics.median(times[n])
        rate = n / med
        base = rate if base is None else base
        row = {
            "batch": n,
            "median_s": med,
            "all_s": times[n],
            "designs_per_s": rate,
            "speedup_vs_batch1": rate / base,
        }
        if previous:
            old_med = statistics.median(before[n])
            row |= {
                "previous_median_s": old_med,
                "previous_all_s": before[n],
                "previous_designs_per_s": n / old_med,
                "speedup_vs_previous": old_med / med,
            }
        rows.append(row)
    out = {
        "study": study_ref,
        "configuration": configuration,
        "bodies": int(rig.body_mass.size),
        "noses": int(rig.nose_u.size),
        "engine": engine,
        "dt_s": options.dt,
        "output_interval_s": options.output_interval,
        "steps": steps,
        "travel_m": options.travel,
        "repeats": repeats,
        "results": rows,
    }
    if previous:
        n = batch_sizes[-1]
        new, old = simulate(rig, chars[n], options), simulate_previous(rig, chars[n], options)
        diff = moment_rms_difference_pct(new, old)
        before_options = previous_options(options)
        out |= {
            "previous_kernel": PREVIOUS_KERNEL,
            "previous_dt_s": before_options.dt,
            "previous_output_interval_s": before_options.output_interval,
            "previous_steps": prepare(rig, chars[batch_sizes[0]], before_options).n_steps,
            # the largest over the batch is the table's; the median says if it is one design
            "moment_rms_difference_pct_vs_previous": float(np.max(diff)),
            "moment_rms_difference_pct_vs_previous_median": float(np.median(diff)),
        }
    return out


def paper_budget(
    n_designs: int = 6804, batch: int = 1024, engine: str = "auto", *, previous: bool = False
) -> dict[str, Any]:
    """Wall time to simulate the paper's leg budget (6804 designs x 3 configurations).

    With ``previous`` (and the checkout's previous kernel) each batch is simulated again by
    the previous kernel right after the current one, at its own step; both walls are sums
    of the same batches' simulate times (decoding the designs is left out of both).
    """
    study = load_study("leg")
    X = _designs(study.space, n_designs, seed=6804)
    previous = previous and engine != "numpy" and has_previous_kernel()
    wall = old_wall = 0.0
    for name, rig in study.rigs.items():
        options = study.sim_options(name, engine=engine)
        for a in range(0, n_designs, batch):
            chars = study.space.decode(X[a : a + batch])
            t0 = time.perf_counter()
            simulate(rig, chars, options)
            wall += time.perf_counter() - t0
            if previous:
                t0 = time.perf_counter()
                simulate_previous(rig, chars, options)
                old_wall += time.perf_counter() - t0
    n_sims = n_designs * len(study.rigs)
    out = {
        "designs": n_designs,
        "configurations": len(study.rigs),
        "simulations": n_sims,
        "batch": batch,
        "wall_s": wall,
        "simulations_per_s": n_sims / wall,
    }
    if previous:
        out |= {
            "previous_kernel": PREVIOUS_KERNEL,
            "previous_wall_s": old_wall,
            "speedup_vs_previous": old_wall / wall,
        }
    return out


def _validate_front(run_dir: Path) -> tuple[float, int]:
    """Wall time of ``pedopt validate --design all`` (every front member, both speeds)."""
    from pedopt.rundir import open_run
    from pedopt.validate import validate

    t0 = time.perf_counter()
    result = validate(open_run(run_dir), "all")
    return time.perf_counter() - t0, int(result.frame["eval"].nunique())


def uncertainty_timing(run_dir: Path, render: Callable[[Path], object]) -> dict[str, Any]:
    """Wall time of ``pedopt uncertainty RUN_DIR`` with its defaults, as ``make
    uncertainty-leg`` runs it once the default run exists: the analysis (default profile,
    the run's seed, ``--jobs 1``), then the report; and the analysis's own stage times.

    ``run_dir`` is a finished calibration (``execute``); the selected design's injury
    moments, which ``pedopt optimise`` adds to its run, are computed first, untimed.
    ``render`` writes the run's report (the command's, passed down: the report is the top
    floor, which only commands import).
    """
    from pedopt.injury import injury_moments
    from pedopt.uncertainty.pipeline import Progress, run_uncertainty

    injury_moments(run_dir, "selected")
    t0 = time.perf_counter()
    result = run_uncertainty(run_dir, profile="default", jobs=1, progress=Progress(False))
    t1 = time.perf_counter()
    render(run_dir)
    t2 = time.perf_counter()
    return {
        "what": "pedopt uncertainty on the bench's first leg calibration (default analysis "
        "profile, --jobs 1), then its report",
        "wall_s": t2 - t0,
        "analysis_s": t1 - t0,
        "report_s": t2 - t1,
        "seeds": len(result.manifest["seeds"]["seeds"]),
        "stages_s": result.manifest["timings_s"],
    }


def optimisation_timing(
    profile: str,
    repeats: int,
    jobs: tuple[int, ...],
    *,
    uncertainty: Callable[[Path], object] | None = None,
) -> dict[str, Any]:
    """Wall time of a leg calibration split into DOE, NSGA-II and I/O, per --jobs value.

    Each finished run is then validated over its whole front (test speed and
    quasi-static); that wall time is recorded beside the calibration's. With
    ``uncertainty`` (the report renderer) the first run is also analysed once
    (:func:`uncertainty_timing`), returned under ``"uncertainty"``.

    The evaluator's own records split the work further: time in the simulator and in
    the objectives (CFC filter, resampling, ratio), summed over its tasks.

    Runs are interleaved over ``jobs`` so load changes hit each alike; medians are
    reported. Also the evaluations and time needed to first reach f1 <= 5%.
    """
    import tempfile

    from pedopt.optimise.driver import Progress, execute, start_run
    from pedopt.optimise.settings import load_settings

    settings = load_settings(profile)
    runs: dict[int, list[dict[str, Any]]] = {j: [] for j in jobs}
    analysed: dict[str, Any] | None = None
    for k in range(repeats):
        for j in jobs:
            # each takes a minute or more, silent otherwise
            print(
                f"bench: leg calibration ('{profile}' profile, --jobs {j}), run {k + 1} of "
                f"{repeats}...",
                file=sys.stderr,
                flush=True,
            )
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                run = start_run(
                    "leg", settings, out_dir=Path(tmp) / "run", jobs=j, progress=Progress(False)
                )
                execute(run)
                wall = time.perf_counter() - t0
                validate_s, front = _validate_front(run.dir)
                manifest = json.loads((run.dir / "manifest.json").read_text())
                hit = next((h for h in run.history if h["best_f1"] <= 0.05), None)
                t = manifest["timings_s"]
                doe_s = t["doe_s"]
                calls = manifest["parallel"]["calls"]
                runs[j].append(
                    {
                        "wall_s": wall,
                        "doe_s": doe_s,
                        "nsga2_s": t["nsga2_s"],
                        "io_s": t["io_s"],
                        # worker time in the simulator and in the objectives (summed over
                        # workers); the rest of DOE + NSGA-II is Kriging, pymoo, bookkeeping
                        "simulator_s": sum(c.get("simulator_s", 0.0) for c in calls),
                        "objectives_s": sum(c.get("objectives_s", 0.0) for c in calls),
                        "evaluations": manifest["evaluations"],
                        "validate_front_s": validate_s,
                        "front_size": front,
                        "best_f1": min(h["best_f1"] for h in run.history),
                        "f1_5pct_evaluations": hit["evaluations"] if hit else None,
                        "f1_5pct_s": (
                            doe_s
                            + sum(
                                h["elapsed_s"]
                                for h in run.history
                                if h["generation"] <= hit["generation"]
                            )
                        )
                        if hit
                        else None,
                    }
                )
                if (
                    uncertainty is not None and not analysed
                ):  # once, on the first run, while it exists
                    print(
                        "bench: pedopt uncertainty of that run (minutes)...",
                        file=sys.stderr,
                        flush=True,
                    )
                    analysed = uncertainty_timing(run.dir, uncertainty)
    summary = {}
    for j, rows in runs.items():
        med = {
            k: statistics.median(r[k] for r in rows)
            for k in (
                "wall_s",
                "doe_s",
                "nsga2_s",
                "io_s",
                "simulator_s",
                "objectives_s",
                "evaluations",
                "validate_front_s",
                "front_size",
                "best_f1",
            )
        }
        hits = [r["f1_5pct_evaluations"] for r in rows if r["f1_5pct_evaluations"] is not None]
        secs = [r["f1_5pct_s"] for r in rows if r["f1_5pct_s"] is not None]
        med["f1_5pct_evaluations"] = statistics.median(hits) if hits else None
        med["f1_5pct_s"] = statistics.median(secs) if secs else None
        summary[str(j)] = {"median": med, "runs": rows}
    base = summary[str(jobs[0])]["median"]["wall_s"]
    for j in jobs:
        summary[str(j)]["speedup_vs_jobs1"] = base / summary[str(j)]["median"]["wall_s"]
    out = {"profile": profile, "repeats": repeats, "jobs": summary}
    if analysed:
        out["uncertainty"] = analysed
    return out


def profile_generation(n_designs: int = 120) -> list[dict[str, Any]]:
    """cProfile of one generation's evaluation (leg, default settings): top functions."""
    import cProfile
    import pstats

    from pedopt.optimise.evaluate import Evaluator
    from pedopt.optimise.settings import load_settings

    settings = load_settings("default")
    study = load_study("leg")
    opts = {n: study.options_from_settings(n, settings) for n in study.configurations}
    X = _designs(study.space, n_designs, seed=1)
    Evaluator(study, settings.objectives, opts).evaluate(X[:2])  # compile outside the profile
    prof = cProfile.Profile()
    prof.enable()
    Evaluator(study, settings.objectives, opts).evaluate(X)
    prof.disable()
    stats = pstats.Stats(prof)
    total = max(stats.total_tt, 1e-12)
    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][3], reverse=True)
    out = []
    for (file, line, func), (_, ncalls, tottime, cumtime, _) in rows[:12]:
        out.append(
            {
                "function": f"{Path(file).name}:{line}({func})",
                "calls": ncalls,
                "self_s": tottime,
                "cumulative_s": cumtime,
                "cumulative_share": cumtime / total,
            }
        )
    return out


IMPACT_FRONT_DESIGNS = 150
"""About the size of a default run's Pareto front (issue 21's "about 150 designs")."""


def impact_timing(
    repeats: int = 3, front_repeats: int = 1, n_front: int = IMPACT_FRONT_DESIGNS
) -> dict[str, Any]:
    """Wall time of one 35 ms strike and of a front-sized batch (``pedopt impact``'s model).

    The paper's Table 4 leg and thigh against the shipped sedan. Each strike is timed from
    the designs to its histories: the standing equilibrium and placing the front
    (``strike.prepare``), then the 35 ms run. The batch repeats the Table 4 design
    ``n_front`` times (a front's designs differ in their tables, not in the work per step).
    The Table 4 designs' damping rate limits (bending simulations) are found once, untimed.
    """
    from pedopt.impact import engine, strike
    from pedopt.impact.files import load_pedestrian, load_vehicle
    from pedopt.impact.pipeline import DEFAULT_DURATION_S, _broadcast

    ped, veh = load_pedestrian(), load_vehicle()
    thigh1, leg1 = strike.table4_limb("thigh"), strike.table4_limb("leg")
    strike.run(*strike.prepare(ped, thigh1, leg1, veh), 1e-3)  # compile/warm outside timing

    def timed(thigh: Any, leg: Any, n: int) -> dict[str, Any]:
        prep, run = [], []
        for _ in range(n):
            t0 = time.perf_counter()
            m, s0 = strike.prepare(ped, thigh, leg, veh)
            t1 = time.perf_counter()
            strike.run(m, s0, DEFAULT_DURATION_S)
            t2 = time.perf_counter()
            prep.append(t1 - t0)
            run.append(t2 - t1)
        total = [a + b for a, b in zip(prep, run, strict=True)]
        return {
            "designs": int(leg.angle.shape[-1]),
            "repeats": n,
            "standing_s": statistics.median(prep),
            "strike_s": statistics.median(run),
            "median_s": statistics.median(total),
            "all_s": total,
        }

    thighN, legN = _broadcast(thigh1, n_front), _broadcast(leg1, n_front)
    return {
        "what": "Table 4 leg and thigh, shipped sedan, 11.1 m/s; wall time of "
        "strike.prepare (standing equilibrium) + strike.run (35 ms)",
        "duration_ms": DEFAULT_DURATION_S * 1e3,
        "dt_s": engine.DT_S,
        "single": timed(thigh1, leg1, repeats),
        "front": timed(thighN, legN, front_repeats),
        "targets_s": {"single": 2.0, "front": 60.0},  # issue 21, "Speed"
    }


def _machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "load_average_at_start": list(os.getloadavg()),
    }


def _print_throughput(r: dict[str, Any]) -> None:
    print(
        f"\n{r['configuration']} ({r['study']}, {r['bodies']} bodies): {r['steps']} steps of "
        f"{r['dt_s']:g} s ({r['engine']} engine), median of {r['repeats']}"
    )
    old = "previous_designs_per_s" in r["results"][0]
    print(
        f"{'batch':>6} {'median s':>10} {'designs/s':>10} {'x batch-1':>10}"
        + (f" {'previous/s':>11} {'x previous':>11}" if old else "")
    )
    for row in r["results"]:
        line = (
            f"{row['batch']:6d} {row['median_s']:10.4f} {row['designs_per_s']:10.1f} "
            f"{row['speedup_vs_batch1']:10.1f}"
        )
        if old:
            line += f" {row['previous_designs_per_s']:11.1f} {row['speedup_vs_previous']:11.2f}"
        print(line)
    if old:
        print(
            f"  previous kernel: {r['previous_steps']} steps of {r['previous_dt_s']:g} s; "
            f"moment RMS difference {r['moment_rms_difference_pct_vs_previous']:.3f} % of its "
            f"peak (largest of the batch; median "
            f"{r['moment_rms_difference_pct_vs_previous_median']:.3f} %)"
        )


def previous_record(path: Path) -> dict[str, Any] | None:
    """What the record at ``path`` (about to be replaced) holds of the figures the previous
    kernel cannot be timed against in the same run: the calibration, the uncertainty
    analysis and the impact model, with the record's date. None without a readable record."""
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    out: dict[str, Any] = {"path": str(path), "started": old.get("started")}
    if "numerics_version" in old:
        out["numerics_version"] = old["numerics_version"]
    opt = old.get("optimisation")
    if opt and "1" in opt.get("jobs", {}):
        out["calibration_s"] = opt["jobs"]["1"]["median"]["wall_s"]
    if "uncertainty" in old:
        out["uncertainty_s"] = old["uncertainty"]["wall_s"]
    if "impact" in old:
        out["impact_single_s"] = old["impact"]["single"]["median_s"]
        out["impact_front_s"] = old["impact"]["front"]["median_s"]
    return out


def run_bench(
    out: Path,
    cases: list[tuple[str, str]],
    repeats: int,
    engine: str,
    optimisation: str | None = None,
    *,
    uncertainty: Callable[[Path], object] | None = None,
) -> dict[str, Any]:
    """Run the benchmarks and write them to ``out`` (JSON).

    ``cases`` are (study, configuration) pairs (see :func:`bench_cases`); each is timed
    against the previous kernel in the same run, as is the paper's budget. The record
    ``out`` held before is read first (:func:`previous_record`). ``uncertainty`` (with an
    ``optimisation`` profile), the command's report renderer, also times the uncertainty
    analysis of the first calibration and its report.
    """
    record: dict[str, Any] = {
        "machine": _machine(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "numerics_version": NUMERICS_VERSION,
        "simulator": [],
    }
    before = previous_record(out)
    if before is not None:
        record["previous_record"] = before
    for study, cfg in cases:
        r = simulator_throughput(cfg, repeats=repeats, engine=engine, study=study, previous=True)
        record["simulator"].append(r)
        _print_throughput(r)
    ref = simulator_throughput("leg_mid_span", repeats=1, engine="numpy")
    record["numpy_reference"] = ref
    print("\nleg_mid_span, numpy reference engine (vectorised over the batch), one run:")
    for row in ref["results"]:
        print(
            f"{row['batch']:6d} {row['median_s']:10.4f} {row['designs_per_s']:10.1f} "
            f"{row['speedup_vs_batch1']:10.1f}"
        )
    pb = paper_budget(engine=engine, previous=True)
    record["paper_budget"] = pb
    print(
        f"\npaper's leg budget: {pb['simulations']} simulations in {pb['wall_s']:.1f} s "
        f"({pb['simulations_per_s']:.0f}/s; MADYMO: 9 s each)"
        + (f"; previous kernel {pb['previous_wall_s']:.1f} s" if "previous_wall_s" in pb else "")
    )
    prof = profile_generation()
    record["profile_generation"] = prof
    print("\none generation (120 leg designs x 3 configurations), by cumulative time:")
    for row in prof[:8]:
        print(
            f"  {row['cumulative_share'] * 100:5.1f}%  {row['cumulative_s']:7.3f} s  "
            f"{row['function']}"
        )
    imp = impact_timing(repeats=repeats, front_repeats=max(1, repeats // 2))
    record["impact"] = imp
    print("\nimpact model (pedopt impact), 35 ms strike, median wall time:")
    for key in ("single", "front"):
        r = imp[key]
        print(
            f"  {r['designs']:4d} design(s): {r['median_s']:6.2f} s (standing "
            f"{r['standing_s']:.2f} s + strike {r['strike_s']:.2f} s; target "
            f"{imp['targets_s'][key]:g} s)"
        )
    if optimisation:
        opt = optimisation_timing(
            optimisation, repeats=max(1, repeats // 2), jobs=(1, 2), uncertainty=uncertainty
        )
        analysed = opt.pop("uncertainty", None)
        record["optimisation"] = opt
        print(f"\nleg calibration, '{optimisation}' profile, median of {opt['repeats']}:")
        print(
            f"{'jobs':>5} {'wall s':>8} {'DOE s':>7} {'NSGA-II s':>10} {'I/O s':>6} "
            f"{'sim s':>6} {'obj s':>6} {'evals':>7} {'evals@f1<=5%':>13} {'s@f1<=5%':>9} "
            f"{'x jobs1':>8}"
        )
        for j, row in opt["jobs"].items():
            m = row["median"]
            e5 = "-" if m["f1_5pct_evaluations"] is None else f"{m['f1_5pct_evaluations']:.0f}"
            s5 = "-" if m["f1_5pct_s"] is None else f"{m['f1_5pct_s']:.1f}"
            print(
                f"{j:>5} {m['wall_s']:8.1f} {m['doe_s']:7.1f} {m['nsga2_s']:10.1f} "
                f"{m['io_s']:6.1f} {m['simulator_s']:6.1f} {m['objectives_s']:6.1f} "
                f"{m['evaluations']:7.0f} {e5:>13} {s5:>9} {row['speedup_vs_jobs1']:8.2f}"
            )
            print(
                f"      validate over the front ({m['front_size']:.0f} designs): "
                f"{m['validate_front_s']:.1f} s"
            )
        if analysed:
            record["uncertainty"] = analysed
            print(
                f"\npedopt uncertainty of the first calibration: {analysed['wall_s']:.0f} s "
                f"(analysis {analysed['analysis_s']:.0f} s, report {analysed['report_s']:.0f} s)"
            )
    record["machine"]["load_average_at_end"] = list(os.getloadavg())
    atomic_write_json(out, record)
    print(f"\nwritten: {out}")
    return record


# ---------------------------------------------------------------------- the docs page's table

PERFORMANCE_PAGE = "docs/performance.md"
"""The page whose generated block ``pedopt bench --readme`` rewrites (the README links to it)."""
BLOCK_BEGIN = "<!-- pedopt bench --readme: generated from benchmarks/results.json; begin -->"
BLOCK_END = "<!-- pedopt bench --readme: end -->"
SECTION_HEADING = "## The latest bench"


def _load(rec: dict[str, Any]) -> str:
    m = rec["machine"]
    start = m["load_average_at_start"][0]
    end = m.get("load_average_at_end", [float("nan")])[0]
    return f"{start:.1f} at the start and {end:.1f} at the end"


def _met(value: float, target: float, *, at_least: bool = False) -> str:
    """``yes``, or ``**no**`` with how far the figure is from its target."""
    if (value >= target) if at_least else (value <= target):
        return "yes"
    return f"**no**: {value / target:.2f}x the target"


def _row(r: dict[str, Any], batch: int) -> dict[str, Any]:
    return next(row for row in r["results"] if row["batch"] == batch)


def _same_run(row: dict[str, Any], *, then: str = "") -> str:
    """The same-run ratio cell: the previous kernel's time over the current one's."""
    if "speedup_vs_previous" not in row:
        return "-"
    return f"{row['speedup_vs_previous']:.2f}x, same run{then}"


def _other_run(rec: dict[str, Any], key: str, unit: str = "s") -> str:
    """The previous record's figure, which was not measured beside this one."""
    before = rec.get("previous_record", {})
    if key not in before:
        return "-"
    value = before[key] / 60 if unit == "min" else before[key]
    version = (
        f", numerics version {before['numerics_version']}" if "numerics_version" in before else ""
    )
    return f"previous record, another run ({before['started']}{version}): {value:.1f} {unit}"


def _paragraph(text: str, *, bullet: bool = False) -> list[str]:
    """Prose wrapped for the page's source (a table's rows are left as they are)."""
    return textwrap.wrap(
        text,
        width=88,
        initial_indent="- " if bullet else "",
        subsequent_indent="  " if bullet else "",
        break_long_words=False,
        break_on_hyphens=False,
    )


def _difference(r: dict[str, Any]) -> str:
    value = r.get("moment_rms_difference_pct_vs_previous")
    if value is None:
        return "-"
    median = r.get("moment_rms_difference_pct_vs_previous_median")
    return f"{value:.3f} %" + ("" if median is None else f" (median {median:.3f} %)")


def _simulator_table(rec: dict[str, Any]) -> list[str]:
    sims = rec["simulator"]
    batches = [row["batch"] for row in sims[0]["results"]]
    top = batches[-1]
    lines = [
        "| configuration | bodies | step | steps | "
        + " | ".join(f"batch {b}" if b == batches[0] else str(b) for b in batches)
        + f" | previous kernel at {top} | speed-up at {top} | speed-up at 1 | "
        "moment RMS difference |",
        "|---|" + "---|" * (len(batches) + 7),
    ]
    for r in sims:
        name = (
            r["configuration"]
            if r["study"] in ("leg", "thigh")
            else (f"{r['configuration']} (example)")
        )
        row, one = _row(r, top), _row(r, batches[0])
        cells = [name, str(r["bodies"]), f"{r['dt_s']:g} s", str(r["steps"])]
        cells += [f"{_row(r, b)['designs_per_s']:.0f}" for b in batches]
        if "previous_designs_per_s" in row:
            cells += [
                f"{row['previous_designs_per_s']:.0f}",
                f"{row['speedup_vs_previous']:.2f}x",
                f"{one['speedup_vs_previous']:.2f}x",
            ]
        else:
            cells += ["-"] * 3
        cells.append(_difference(r))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _targets_table(rec: dict[str, Any]) -> list[str]:
    sims = rec["simulator"]
    mid = next((r for r in sims if r["configuration"] == "leg_mid_span"), sims[0])
    batches = [row["batch"] for row in mid["results"]]
    top, one = _row(mid, batches[-1]), _row(mid, batches[0])
    pb = rec["paper_budget"]
    t = TARGETS
    lines = [
        "| figure | measured | target | met | against the previous kernel |",
        "|---|---|---|---|---|",
        f"| leg mid span, batch {batches[-1]} | {top['designs_per_s']:.0f} /s | "
        f">= {t['designs_per_s']:.0f} /s | "
        f"{_met(top['designs_per_s'], t['designs_per_s'], at_least=True)} | {_same_run(top)} |",
        f"| one design alone (leg mid span, `simulate` of {batches[0]} design) | "
        f"{one['median_s'] * 1e3:.2f} ms | <= {t['one_design_s'] * 1e3:g} ms | "
        f"{_met(one['median_s'], t['one_design_s'])} | {_same_run(one)} |",
        f"| the paper's leg budget, {pb['designs']} designs x {pb['configurations']} "
        f"configurations ({pb['simulations']} simulations, batches of {pb['batch']}) | "
        f"{pb['wall_s']:.1f} s ({pb['simulations_per_s']:.0f} /s; MADYMO at the paper's 9 s "
        f"each: {pb['simulations'] * 9 / 3600:.0f} h) | <= {t['paper_budget_s']:g} s | "
        f"{_met(pb['wall_s'], t['paper_budget_s'])} | "
        + _same_run(pb, then=f": {pb['previous_wall_s']:.1f} s" if "previous_wall_s" in pb else "")
        + " |",
    ]
    opt = rec.get("optimisation")
    if opt:
        m = opt["jobs"]["1"]["median"]
        other = m["doe_s"] + m["nsga2_s"] - m["simulator_s"] - m["objectives_s"]
        outputs = m["wall_s"] - m["doe_s"] - m["nsga2_s"] - m["io_s"]
        lines.append(
            f"| the default leg calibration ({m['evaluations']:.0f} evaluations, median of "
            f"{opt['repeats']}, compile cached; `make optimise-leg` adds injury moments and "
            f"the report) | {m['wall_s']:.1f} s: DOE {m['doe_s']:.1f} s, NSGA-II "
            f"{m['nsga2_s']:.1f} s, checkpoints {m['io_s']:.1f} s, set-up, final tables and plots "
            f"{outputs:.1f} s; of DOE + NSGA-II, simulator {m['simulator_s']:.1f} s, "
            f"objectives {m['objectives_s']:.1f} s, Kriging, pymoo and bookkeeping "
            f"{other:.1f} s | <= {t['calibration_s']:g} s | "
            f"{_met(m['wall_s'], t['calibration_s'])} | {_other_run(rec, 'calibration_s')} |"
        )
    unc = rec.get("uncertainty")
    if unc:
        stages = ", ".join(f"{k.removesuffix('_s')} {v:.0f} s" for k, v in unc["stages_s"].items())
        lines.append(
            f"| `make uncertainty-leg` once the default run exists: `pedopt uncertainty` "
            f"(default profile, {unc['seeds']} seeds, `--jobs 1`) on the first calibration "
            f"above, then its report | {unc['wall_s'] / 60:.1f} min ({unc['wall_s']:.0f} s: "
            f"{stages}; report {unc['report_s']:.0f} s) | "
            f"<= {t['uncertainty_s'] / 60:g} min | {_met(unc['wall_s'], t['uncertainty_s'])} | "
            f"{_other_run(rec, 'uncertainty_s', 'min')} |"
        )
    imp = rec.get("impact")
    if imp:
        for key, what in (("single", "one strike"), ("front", "a front")):
            r = imp[key]
            target = imp["targets_s"][key]
            lines.append(
                f"| the impact model, {what} ({r['designs']} design{'s' * (r['designs'] > 1)}"
                f", {imp['duration_ms']:g} ms, median of {r['repeats']}) | "
                f"{r['median_s']:.2f} s (standing {r['standing_s']:.2f} s + strike "
                f"{r['strike_s']:.2f} s) | <= {target:g} s | {_met(r['median_s'], target)} | "
                f"{_other_run(rec, f'impact_{key}_s')} |"
            )
    return lines


def _also_measured(rec: dict[str, Any]) -> list[str]:
    opt = rec.get("optimisation")
    if not opt:
        return []
    m = opt["jobs"]["1"]["median"]
    lines = []
    if "validate_front_s" in m:
        lines += _paragraph(
            f"`pedopt validate --design all` on the calibration ({m['front_size']:.0f} front "
            f"members, test speed and 0.01 m/s, every configuration): "
            f"{m['validate_front_s']:.1f} s (an earlier target, under a minute: "
            f"{_met(m['validate_front_s'], 60)}).",
            bullet=True,
        )
    j2 = opt["jobs"].get("2")
    if j2:
        lines += _paragraph(
            f"The calibration with `--jobs 2` against `--jobs 1`: "
            f"{j2['speedup_vs_jobs1']:.2f}x ({j2['median']['wall_s']:.1f} s).",
            bullet=True,
        )
    return ["", "Also measured:", "", *lines] if lines else []


def performance_section(rec: dict[str, Any]) -> str:
    """The performance page's generated block, written from a bench record (results.json).

    A figure the record does not hold (an older record's, or one the run skipped) is "-".
    """
    sims = rec["simulator"]
    top = sims[0]["results"][-1]["batch"]
    prev_dt = sims[0].get("previous_dt_s")
    version = (
        f" under numerics version {rec['numerics_version']}" if "numerics_version" in rec else ""
    )
    step = f", at its own step of {prev_dt:g} s" if prev_dt else ""
    lines = [
        SECTION_HEADING,
        "",
        *_paragraph(
            "Written by `pedopt bench --readme` from `benchmarks/results.json`, which "
            f"`make bench` wrote on {rec['started']}{version} ({rec['machine']['cpus']} "
            f"cores, shared; load average {_load(rec)}). Simulator figures are medians of "
            f"{sims[0]['repeats']} interleaved repeats, each simulation at the step shown to "
            "the corridor's end plus 2 mm. The previous kernel, "
            f"{sims[0].get('previous_kernel', PREVIOUS_KERNEL)}, ran each batch right after "
            f"the current one{step}, so every speed-up (its time over the current kernel's "
            "to the same travel) comes from the same run."
        ),
        "",
        "**Simulator, design-simulations per second (numba engine, both cores):**",
        "",
        *_simulator_table(rec),
        "",
        *_paragraph(
            "The moment RMS difference is the RMS of the current kernel's segment moment "
            "minus the previous kernel's, over the previous kernel's samples (the current "
            "curve interpolated to its deflections where the two sample differently), in % "
            "of the previous kernel's peak absolute moment: the largest over the batch of "
            f"{top} designs, and their median. The previous kernel runs at its own step, so "
            "the two need not "
            f"agree to the bit; its own step error is {PREVIOUS_KERNEL_ERROR}, so a "
            "difference of that size is expected and is not by itself an error of either. "
            '"-": not in this record.'
        ),
        "",
        *_paragraph(
            "**Against the targets of issue 24** (the ratio is the previous kernel's time "
            "over the current one's where both ran in this bench; where the previous kernel "
            "cannot be plugged into the pipeline, the figure of the record this one "
            "replaced, from another run on a possibly differently loaded machine, not a "
            "same-run ratio):"
        ),
        "",
        *_targets_table(rec),
        *_also_measured(rec),
    ]
    ref = rec.get("numpy_reference")
    if ref:
        rates = ", ".join(f"{row['designs_per_s']:.1f}" for row in ref["results"])
        batches = ", ".join(str(row["batch"]) for row in ref["results"])
        lines += [
            "",
            *_paragraph(
                "The numpy reference engine (vectorised over the batch; one run, not a "
                f"median) reaches {rates} designs/s at batches {batches} on leg mid span."
            ),
        ]
    prof = rec.get("profile_generation")
    if prof:
        lines += [
            "",
            "**Profile of one generation** (120 leg designs x 3 configurations, cProfile of",
            "the evaluation, largest cumulative times):",
            "",
            "| function | calls | cumulative s | share |",
            "|---|---|---|---|",
        ]
        for row in prof[:8]:
            lines.append(
                f"| `{row['function']}` | {row['calls']} | {row['cumulative_s']:.3f} | "
                f"{row['cumulative_share'] * 100:.0f} % |"
            )
    return "\n".join(lines) + "\n"


def write_performance_block(page: Path, rec: dict[str, Any]) -> None:
    """Replace the text between the page's two generated-block markers; keep the rest.

    Raises :class:`~pedopt.errors.UserError` when a marker is missing or out of order, so
    a hand-edited page is never half rewritten.
    """
    from pedopt.errors import UserError
    from pedopt.io import atomic_write_text

    text = page.read_text(encoding="utf-8")
    start, end = text.find(BLOCK_BEGIN), text.find(BLOCK_END)
    if start < 0 or end < start:
        raise UserError(
            f"{page}: expected the lines {BLOCK_BEGIN!r} and then {BLOCK_END!r} around the "
            "generated bench block"
        )
    head = text[: start + len(BLOCK_BEGIN)]
    atomic_write_text(page, head + "\n" + performance_section(rec) + text[end:])
