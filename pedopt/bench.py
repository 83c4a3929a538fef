"""Benchmarks: simulator throughput by batch size, measured side by side in one run."""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from pedopt.config import repo_root
from pedopt.io import atomic_write_json
from pedopt.sim.simulate import simulate
from pedopt.study import load_study

BATCH_SIZES = (1, 64, 256, 1024)


def _designs(space: Any, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return space.lower + rng.random((n, space.n_var)) * (space.upper - space.lower)


def simulator_throughput(
    configuration: str = "leg_mid_span",
    batch_sizes: tuple[int, ...] = BATCH_SIZES,
    repeats: int = 3,
    engine: str = "auto",
    dt: float = 1e-5,
) -> dict[str, Any]:
    """Median design-simulations per second for each batch size, to the corridor's end.

    All batch sizes are timed in interleaved rounds so machine noise hits them alike;
    the speed-up is each batch's per-design throughput over batch 1's, same run.
    """
    segment = configuration.split("_", 1)[0]
    study = load_study(segment)
    rig = study.rigs[configuration]
    options = study.sim_options(configuration, dt=dt, engine=engine)
    chars = {n: study.space.decode(_designs(study.space, n, seed=n)) for n in batch_sizes}
    simulate(rig, chars[batch_sizes[0]], options)  # compile / warm caches
    times: dict[int, list[float]] = {n: [] for n in batch_sizes}
    for _ in range(repeats):
        for n in batch_sizes:
            t0 = time.perf_counter()
            res = simulate(rig, chars[n], options)
            times[n].append(time.perf_counter() - t0)
            if not np.all(res.status == 0):
                raise RuntimeError(f"benchmark designs failed: status {np.bincount(res.status)}")
    steps = int(round((options.travel / options.ram_speed) / dt))
    rows = []
    base = None
    for n in batch_sizes:
        med = statistics.median(times[n])
        rate = n / med
        base = rate if base is None else base
        rows.append(
            {
                "batch": n,
                "median_s": med,
                "all_s": times[n],
                "designs_per_s": rate,
                "speedup_vs_batch1": rate / base,
            }
        )
    return {
        "configuration": configuration,
        "engine": engine,
        "dt_s": dt,
        "steps": steps,
        "travel_m": options.travel,
        "repeats": repeats,
        "results": rows,
    }


def run_bench(out: Path, configurations: list[str], repeats: int, engine: str) -> dict[str, Any]:
    """Run the simulator benchmarks and write them to ``out`` (JSON)."""
    record: dict[str, Any] = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
        },
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "simulator": [],
    }
    for cfg in configurations:
        r = simulator_throughput(cfg, repeats=repeats, engine=engine)
        record["simulator"].append(r)
        print(
            f"\n{cfg}: {r['steps']} steps of {r['dt_s']:g} s ({r['engine']} engine), "
            f"median of {repeats}"
        )
        print(f"{'batch':>6} {'median s':>10} {'designs/s':>10} {'x batch-1':>10}")
        for row in r["results"]:
            print(
                f"{row['batch']:6d} {row['median_s']:10.4f} {row['designs_per_s']:10.1f} "
                f"{row['speedup_vs_batch1']:10.1f}"
            )
    atomic_write_json(out, record)
    print(f"\nwritten: {out}")
    return record


def _cmd_bench(args: argparse.Namespace) -> int:
    configs = (
        [
            "leg_proximal_third",
            "leg_mid_span",
            "leg_distal_third",
            "thigh_distal_third",
            "thigh_mid_span",
        ]
        if args.all
        else [args.configuration]
    )
    run_bench(Path(args.out), configs, args.repeats, args.engine)
    return 0


def register_cli(subparsers: Any) -> None:
    """Add ``pedopt bench``."""
    p = subparsers.add_parser("bench", help="measure simulator throughput")
    p.add_argument("--configuration", default="leg_mid_span")
    p.add_argument("--all", action="store_true", help="all five configurations")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--engine", default="auto", choices=["auto", "numpy", "numba"])
    p.add_argument("--out", default=str(repo_root() / "benchmarks" / "results.json"))
    p.set_defaults(func=_cmd_bench)
