"""Benchmarks: simulator throughput, the paper's budget, a profile and calibration timings.

Figures are medians of repeated runs, and ratios (batch speed-up, --jobs scaling,
the speed-up over the previous kernel) come from runs interleaved in the same
session, because this machine is shared and noisy. The previous kernel is
``benchmarks/kernel_v1.py``, a frozen copy of the compiled engine as it was before
issue 14, run on the same prepared problems the way :func:`simulate` ran it then. It is
not part of the installed package: outside a checkout of the repository the bench times
the current kernel alone and says so.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from pedopt.config import repo_root
from pedopt.io import atomic_write_json
from pedopt.sim.simulate import allocate, prepare, simulate
from pedopt.study import load_study

BATCH_SIZES = (1, 64, 256, 1024)
SHIPPED = (
    "leg_proximal_third",
    "leg_mid_span",
    "leg_distal_third",
    "thigh_distal_third",
    "thigh_mid_span",
)
PREVIOUS_KERNEL = "`benchmarks/kernel_v1.py` (the compiled engine before issue 14, frozen)"
PREVIOUS_KERNEL_FILE = repo_root() / "benchmarks" / "kernel_v1.py"
_PREVIOUS_MODULE = "pedopt_benchmarks_kernel_v1"  # not a pedopt module: it is not shipped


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
    return PREVIOUS_KERNEL_FILE.is_file()


def _previous_kernel() -> ModuleType:
    module = sys.modules.get(_PREVIOUS_MODULE)
    if module is None:
        spec = importlib.util.spec_from_file_location(_PREVIOUS_MODULE, PREVIOUS_KERNEL_FILE)
        module = importlib.util.module_from_spec(spec)
        sys.modules[_PREVIOUS_MODULE] = module
        spec.loader.exec_module(module)
    return module


def simulate_previous(rig: Any, chars: Any, options: Any) -> Any:
    """The previous kernel on the problem ``simulate`` would solve, as simulate ran it."""
    problem = prepare(rig, chars, options)
    return _previous_kernel().run(problem, allocate(problem))


def max_relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    """Largest |a - b| over max |a| (NaN where both are NaN; inf if the NaNs differ)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not np.array_equal(np.isnan(a), np.isnan(b)):
        return float("inf")
    ok = ~np.isnan(a)
    scale = float(np.max(np.abs(a[ok]))) if ok.any() else 0.0
    diff = float(np.max(np.abs(a[ok] - b[ok]))) if ok.any() else 0.0
    return diff / scale if scale > 0 else diff


def _check(res: Any) -> None:
    if not np.all(res.status == 0):
        raise RuntimeError(f"benchmark designs failed: status {np.bincount(res.status)}")


def simulator_throughput(
    configuration: str = "leg_mid_span",
    batch_sizes: tuple[int, ...] = BATCH_SIZES,
    repeats: int = 3,
    engine: str = "auto",
    dt: float = 1e-5,
    *,
    study: str | None = None,
    previous: bool = False,
) -> dict[str, Any]:
    """Median design-simulations per second for each batch size, to the corridor's end.

    All batch sizes are timed in interleaved rounds so machine noise hits them alike;
    the speed-up is each batch's per-design throughput over batch 1's, same run. With
    ``previous`` (and a checkout that has it: :func:`has_previous_kernel`) the previous
    kernel runs each batch right after the current one, and
    each row also holds its median and the ratio of the two; the outputs of both on the
    largest batch are compared (the speed-up is for the same numbers). ``study`` is a
    shipped segment or a study file (default: the configuration's segment).
    """
    study_ref = study or configuration.split("_", 1)[0]
    s = _bench_study(study_ref)
    rig = s.rigs[configuration]
    options = s.sim_options(configuration, dt=dt, engine=engine)
    previous = previous and engine != "numpy"
    if previous and not has_previous_kernel():
        print(f"no previous kernel at {PREVIOUS_KERNEL_FILE} (it is in the repository only):")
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
        "dt_s": dt,
        "steps": steps,
        "travel_m": options.travel,
        "repeats": repeats,
        "results": rows,
    }
    if previous:
        n = batch_sizes[-1]
        new, old = simulate(rig, chars[n], options), simulate_previous(rig, chars[n], options)
        out["previous_kernel"] = PREVIOUS_KERNEL
        out["max_relative_difference_vs_previous"] = max(
            max_relative_difference(getattr(old, f), getattr(new, f))
            for f in ("moment", "ram_force", "elastic", "damping", "energy")
        )
    return out


def paper_budget(n_designs: int = 6804, batch: int = 1024, engine: str = "auto") -> dict[str, Any]:
    """Wall time to simulate the paper's leg budget (6804 designs x 3 configurations)."""
    study = load_study("leg")
    X = _designs(study.space, n_designs, seed=6804)
    t0 = time.perf_counter()
    for name, rig in study.rigs.items():
        options = study.sim_options(name, engine=engine)
        for a in range(0, n_designs, batch):
            simulate(rig, study.space.decode(X[a : a + batch]), options)
    wall = time.perf_counter() - t0
    n_sims = n_designs * len(study.rigs)
    return {
        "designs": n_designs,
        "configurations": len(study.rigs),
        "simulations": n_sims,
        "batch": batch,
        "wall_s": wall,
        "simulations_per_s": n_sims / wall,
    }


def _validate_front(run_dir: Path) -> tuple[float, int]:
    """Wall time of ``pedopt validate --design all`` (every front member, both speeds)."""
    from pedopt.rundir import open_run
    from pedopt.validate import validate

    t0 = time.perf_counter()
    result = validate(open_run(run_dir), "all")
    return time.perf_counter() - t0, int(result.frame["eval"].nunique())


def optimisation_timing(profile: str, repeats: int, jobs: tuple[int, ...]) -> dict[str, Any]:
    """Wall time of a leg calibration split into DOE, NSGA-II and I/O, per --jobs value.

    Each finished run is then validated over its whole front (test speed and
    quasi-static); that wall time is recorded beside the calibration's.

    The evaluator's own records split the work further: time in the simulator and in
    the objectives (CFC filter, resampling, ratio), summed over its tasks.

    Runs are interleaved over ``jobs`` so load changes hit each alike; medians are
    reported. Also the evaluations and time needed to first reach f1 <= 5%.
    """
    import json
    import tempfile

    from pedopt.optimise.driver import Progress, execute, start_run
    from pedopt.optimise.settings import load_settings

    settings = load_settings(profile)
    runs: dict[int, list[dict[str, Any]]] = {j: [] for j in jobs}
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
    return {"profile": profile, "repeats": repeats, "jobs": summary}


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
            f"  largest difference from the previous kernel: "
            f"{r['max_relative_difference_vs_previous']:.1e} (relative)"
        )


def run_bench(
    out: Path,
    cases: list[tuple[str, str]],
    repeats: int,
    engine: str,
    optimisation: str | None = None,
) -> dict[str, Any]:
    """Run the benchmarks and write them to ``out`` (JSON).

    ``cases`` are (study, configuration) pairs (see :func:`bench_cases`); each is timed
    against the previous kernel in the same run.
    """
    record: dict[str, Any] = {
        "machine": _machine(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "simulator": [],
    }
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
    pb = paper_budget(engine=engine)
    record["paper_budget"] = pb
    print(
        f"\npaper's leg budget: {pb['simulations']} simulations in {pb['wall_s']:.1f} s "
        f"({pb['simulations_per_s']:.0f}/s; MADYMO: 9 s each)"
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
        opt = optimisation_timing(optimisation, repeats=max(1, repeats // 2), jobs=(1, 2))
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


def performance_section(rec: dict[str, Any]) -> str:
    """The performance page's generated block, written from a bench record (results.json)."""
    sims = rec["simulator"]
    batches = [row["batch"] for row in sims[0]["results"]]
    top = batches[-1]
    lines = [
        SECTION_HEADING,
        "",
        "Written by `pedopt bench --readme` from `benchmarks/results.json`, which `make bench`",
        f"wrote on {rec['started']} ({rec['machine']['cpus']} cores, shared; load average",
        f"{_load(rec)}). Simulator figures are medians of {sims[0]['repeats']} interleaved",
        "repeats, each simulation at the step shown to the corridor's end plus 2 mm. The",
        f"previous kernel, {PREVIOUS_KERNEL},",
        "ran each batch right after the current one, so every ratio comes from the same run.",
        "",
        "**Simulator, design-simulations per second (numba engine, both cores):**",
        "",
        "| configuration | bodies | steps | "
        + " | ".join(f"batch {b}" if b == batches[0] else str(b) for b in batches)
        + f" | previous kernel at {top} | speed-up at {top} | speed-up at 1 | "
        "largest difference |",
        "|---|" + "---|" * (len(batches) + 6),
    ]
    for r in sims:
        name = (
            r["configuration"]
            if r["study"] in ("leg", "thigh")
            else (f"{r['configuration']} (example)")
        )
        row = _row(r, top)
        cells = [name, str(r["bodies"]), str(r["steps"])]
        cells += [f"{_row(r, b)['designs_per_s']:.0f}" for b in batches]
        cells += [
            f"{row['previous_designs_per_s']:.0f}",
            f"{row['speedup_vs_previous']:.2f}x",
            f"{_row(r, batches[0])['speedup_vs_previous']:.2f}x",
            f"{r['max_relative_difference_vs_previous']:.0e}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    mid = next((r for r in sims if r["configuration"] == "leg_mid_span"), sims[0])
    one = _row(mid, batches[0])
    pb = rec["paper_budget"]
    lines += [
        "",
        "The largest difference is the largest |current - previous| over the previous",
        "kernel's largest value, over moment, ram force, restraint torques and energies of",
        f"the batch of {top}: 0 means the same numbers to the last bit.",
        "",
        "**Against the targets of issue 14:**",
        "",
        "| figure | measured | target | met |",
        "|---|---|---|---|",
        f"| leg mid span, batch {top} | {_row(mid, top)['designs_per_s']:.0f} /s "
        f"({_row(mid, top)['speedup_vs_previous']:.2f}x the previous kernel) | >= 3000 /s | "
        f"{_met(_row(mid, top)['designs_per_s'], 3000, at_least=True)} |",
        f"| one design alone (leg mid span, `simulate` of 1 design) | "
        f"{one['median_s'] * 1e3:.2f} ms ({one['speedup_vs_previous']:.2f}x) | <= 1.5 ms | "
        f"{_met(one['median_s'], 1.5e-3)} |",
        f"| the paper's leg budget, {pb['designs']} designs x {pb['configurations']} "
        f"configurations ({pb['simulations']} simulations, batches of {pb['batch']}) | "
        f"{pb['wall_s']:.1f} s ({pb['simulations_per_s']:.0f} /s; MADYMO at the paper's 9 s "
        f"each: {pb['simulations'] * 9 / 3600:.0f} h) | <= 10 s | "
        f"{_met(pb['wall_s'], 10)} |",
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
            f"{other:.1f} s | <= 40 s | {_met(m['wall_s'], 40)} |"
        )
        if "validate_front_s" in m:
            lines.append(
                f"| `pedopt validate --design all` on that run ({m['front_size']:.0f} front "
                f"members, test speed and 0.01 m/s, every configuration) | "
                f"{m['validate_front_s']:.1f} s | < 60 s | {_met(m['validate_front_s'], 60)} |"
            )
        j2 = opt["jobs"].get("2")
        if j2:
            lines.append(
                f"| `--jobs 2` against `--jobs 1` | {j2['speedup_vs_jobs1']:.2f}x "
                f"({j2['median']['wall_s']:.1f} s) | - | - |"
            )
    ref = rec.get("numpy_reference")
    if ref:
        rates = ", ".join(f"{row['designs_per_s']:.1f}" for row in ref["results"])
        lines += [
            "",
            "The numpy reference engine (vectorised over the batch; one run, not a median)",
            f"reaches {rates} designs/s at batches {', '.join(map(str, batches))} on leg mid",
            "span.",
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
