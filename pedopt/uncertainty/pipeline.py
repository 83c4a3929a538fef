"""The uncertainty analysis of a finished run: checkpointed stages, then tables and plots.

Stages, in order, each written atomically when it ends and listed in
``checkpoint/state.json``, so a killed analysis resumed with ``resume=True`` repeats none
of them (the Sobol' stages also checkpoint every block of simulations, the calibrations
every generation) and ends with the same tables:

1. ``near_optimal``: injury moments of every Pareto member and every evaluated design
   within ``delta_f1`` of the best f1 (``near_optimal.csv``); ``near_optimal_walk``:
   random walks that explore that set further (:mod:`pedopt.uncertainty.explore`,
   ``near_optimal_walk.csv``);
2. ``risk_target``: the selected design at 50%-risk targets spread over the stated
   uncertainty of the target (``risk_target.csv``);
3. ``sobol_bounds``, ``sobol_neighbourhood``: Sobol' indices of f1, each NRMS and each
   injury moment over the bounds and around the selected design;
4. ``seeds``: ``seeds`` calibrations in all (the run, ``--reuse`` runs, new seeds) and
   their selected designs' f1, variables and injury moments (``seeds.csv``);
5. ``corridor_scatter``: calibrations to corridors drawn from the band
   (``corridor_scatter.csv``);
6. ``combined``: the designs of 1 (evaluated and explored), 4 and 5 at the targets of 2;

then ``injury_spread.csv``, ``sobol.csv``, ``identifiability.csv``, the plots and the
manifest. The pipeline returns its results and writes no report: the caller (``pedopt
uncertainty``) renders the run's ``report.html`` with its uncertainty section, so the report
stays the top floor and imports the analysis, not the other way round.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.stats import norm

from pedopt import __version__, plotting
from pedopt.errors import UserError
from pedopt.injury import PAPER_INJURY_MOMENTS_NM
from pedopt.io import atomic_write_csv, atomic_write_json
from pedopt.optimise.evaluate import Evaluator
from pedopt.parallel import check_backend
from pedopt.rundir import CONFIG, EVALUATIONS, PARETO, RunData, config_differences, open_run
from pedopt.sensitivity import neighbourhood_bounds
from pedopt.uncertainty import files
from pedopt.uncertainty.calibrations import (
    Prefixed,
    calibrate,
    check_reusable,
    scatter_draws,
    seed_list,
    with_seed,
    write_scatter_corridors,
)
from pedopt.uncertainty.explore import walk
from pedopt.uncertainty.moments import InjuryMoments
from pedopt.uncertainty.settings import (
    CORRIDOR_SCATTER_SOURCE,
    UncertaintySettings,
    failure_scatter,
    risk_target_source,
    scatter_sd,
    settings_from_dict,
    uncertainty_settings,
)
from pedopt.uncertainty.sobol import (
    Region,
    SobolBudget,
    choose_method,
    output_names,
    sobol_region,
    summary,
)
from pedopt.uncertainty.spread import Variables, identifiability, spread_rows, spread_table

STAGES = (
    "near_optimal",
    "near_optimal_walk",
    "risk_target",
    "sobol_bounds",
    "sobol_neighbourhood",
    "seeds",
    "corridor_scatter",
    "combined",
)


class Progress:
    """Status lines on stderr: every line on a terminal, otherwise one per ``interval_s``.

    Stage starts and ends are always printed (``force``); ``enabled=False`` silences all.
    """

    def __init__(
        self, enabled: bool = True, *, interval_s: float = 30.0, stream: Any = None
    ) -> None:
        self.enabled = enabled
        self.interval_s = interval_s
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = -math.inf

    def __call__(self, message: str, *, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if force or self.tty or now - self._last >= self.interval_s:
            print(f"pedopt uncertainty: {message}", file=self.stream, flush=True)
            self._last = now


@dataclass
class UncertaintyResult:
    """What an analysis wrote (tables as read back) and where."""

    folder: Path
    injury_spread: pd.DataFrame
    sobol: pd.DataFrame
    identifiability: pd.DataFrame
    manifest: dict[str, Any] = field(default_factory=dict)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def read_truth(path: str | os.PathLike, names: Sequence[str]) -> np.ndarray:
    """A known design: a CSV with one row of the variables, or JSON with ``variables``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--truth {path}: no such file; expected a CSV or JSON design")
    if path.suffix.lower() == ".json":
        data = json.loads(path.read_text())
        values = data.get("variables", data)
        missing = [n for n in names if n not in values]
        if missing:
            raise UserError(f"--truth {path}: lacks {', '.join(missing[:4])}")
        return np.array([float(values[n]) for n in names])
    frame = pd.read_csv(path)
    missing = [n for n in names if n not in frame.columns]
    if missing or len(frame) != 1:
        raise UserError(
            f"--truth {path}: expected one row with every variable as a column "
            f"({'missing ' + ', '.join(missing[:4]) if missing else f'{len(frame)} rows'})"
        )
    return frame[list(names)].to_numpy(dtype=float)[0]


class Analysis:
    """One uncertainty analysis of a run, bound to ``RUN_DIR/uncertainty/``."""

    def __init__(
        self,
        run: RunData,
        settings: UncertaintySettings,
        *,
        jobs: int = 1,
        scheduler: str | None = None,
        reuse: Sequence[str | os.PathLike] = (),
        truth: str | os.PathLike | None = None,
        progress: Callable[..., None] | None = None,
        on_stage: Callable[[str], None] | None = None,
    ) -> None:
        check_backend(jobs, scheduler)
        self.run = run
        self.settings = settings
        self.jobs = jobs
        self.scheduler = scheduler
        self.reuse = [Path(p) for p in reuse]
        self.truth_path = None if truth is None else Path(truth)
        self.progress = progress or Progress()
        self.on_stage = on_stage
        self.folder = run.dir / files.FOLDER
        self.ckpt = self.folder / files.CHECKPOINT
        space = run.study.space
        self.names = list(space.names)
        self.configurations = run.study.configurations
        self.truth = None if truth is None else read_truth(truth, self.names)
        sel = run.require_selected()
        self.selected_eval = int(sel["eval"])
        self.x_selected = run.designs("selected")[1][0]
        self.scatter = failure_scatter(run.study)
        self.risk_source = risk_target_source(self.scatter)
        self.evaluator = Evaluator(
            run.study,
            run.settings.objectives,
            {n: run.sim_options(n) for n in self.configurations},
            jobs=jobs,
            scheduler=scheduler,
        )
        self.injury = InjuryMoments(run, self.evaluator)
        self.done: list[str] = []
        self.timings: dict[str, float] = {}
        self.reused_seeds = [check_reusable(run, p) for p in self.reuse]

    # ---------------------------------------------------------------- config and state
    def config(self) -> dict[str, Any]:
        return {
            "settings": self.settings.to_dict(),
            "run": {
                "config_digest": _digest(self.run.dir / CONFIG),
                "evaluations_digest": _digest(self.run.dir / EVALUATIONS),
                "selected_eval": self.selected_eval,
            },
            "reuse": [str(p.resolve()) for p in self.reuse],
            "truth": None if self.truth is None else [float(v) for v in self.truth],
        }

    def _adopt_stored_inputs(self, stored: dict[str, Any]) -> None:
        """A resume without --truth or --reuse keeps the ones the analysis was made with."""
        if self.truth is None and stored.get("truth") is not None:
            self.truth = np.asarray(stored["truth"], dtype=float)
        if not self.reuse and stored.get("reuse"):
            self.reuse = [Path(p) for p in stored["reuse"]]
            self.reused_seeds = [check_reusable(self.run, p) for p in self.reuse]

    def open(self, resume: bool) -> None:
        """Create the folder, or check it against this analysis and load its state."""
        path = self.folder / files.CONFIG
        config = self.config()
        if path.is_file():
            if not resume:
                raise FileExistsError(
                    f"{self.folder} holds an uncertainty analysis; pass --resume to continue "
                    "(or re-render) it, or remove the folder to start again"
                )
            stored = json.loads(path.read_text())
            self._adopt_stored_inputs(stored)
            config = self.config()
            changes = config_differences(stored, json.loads(json.dumps(config)))
            if changes:
                raise UserError(
                    f"refusing to resume {self.folder}: the analysis changed: "
                    + "; ".join(changes[:6])
                )
            state_path = self.ckpt / files.STATE
            if state_path.is_file():
                state = json.loads(state_path.read_text())
                self.done = list(state["done"])
                self.timings = dict(state["timings"])
        else:
            atomic_write_json(path, config)

    def _finish(self, stage: str, seconds: float) -> None:
        self.done.append(stage)
        self.timings[f"{stage}_s"] = round(self.timings.get(f"{stage}_s", 0.0) + seconds, 3)
        atomic_write_json(self.ckpt / files.STATE, {"done": self.done, "timings": self.timings})
        self.progress(f"stage {stage} done ({seconds:.1f} s)", force=True)
        if self.on_stage is not None:
            self.on_stage(stage)

    def execute(self) -> UncertaintyResult:
        try:
            for stage in STAGES:
                if stage in self.done:
                    continue
                self.progress(f"stage {STAGES.index(stage) + 1}/{len(STAGES)}: {stage}", force=True)
                t0 = time.perf_counter()
                getattr(self, f"stage_{stage}")()
                self._finish(stage, time.perf_counter() - t0)
        finally:
            self.evaluator.close()
        return self.write_outputs()

    # ---------------------------------------------------------------- helpers
    def _moment_columns(self) -> list[str]:
        return [f"{c}_injury_Nm" for c in self.configurations]

    def _table(self, name: str) -> pd.DataFrame:
        return pd.read_csv(self.folder / name)

    def _X(self, frame: pd.DataFrame) -> np.ndarray:
        return frame[self.names].to_numpy(dtype=float)

    def _risk_targets(self) -> pd.DataFrame:
        n = self.settings.risk_points
        p = (np.arange(n) + 0.5) / n
        rows = []
        for name in self.configurations:
            median = self.injury.nominal[name]
            s = self.scatter[name]
            sd = scatter_sd(s.sd_Nm, s.mean_Nm, s.n, median, self.settings.risk_spread)
            for pi, target in zip(p, median + sd * norm.ppf(p), strict=True):
                rows.append(
                    {
                        "configuration": name,
                        "probability": float(pi),
                        "nominal_Nm": median,
                        "sd_Nm": sd,
                        "target_Nm": float(max(target, 1e-6)),
                    }
                )
        return pd.DataFrame(rows)

    # ---------------------------------------------------------------- stages
    def stage_near_optimal(self) -> None:
        evals = self.run.table(EVALUATIONS)
        front = self.run.table(PARETO)
        penalty = self.run.settings.objectives.penalty
        valid = evals[(evals["f1"] < penalty) & (evals["f2"] < penalty)]
        best = float(valid["f1"].min())
        near = valid["f1"] <= best + self.settings.delta_f1
        keep = evals["eval"].isin(valid["eval"][near]) | evals["eval"].isin(front["eval"])
        rows = evals[keep].copy()
        rows["on_pareto"] = rows["eval"].isin(front["eval"])
        rows["near_optimal"] = rows["eval"].isin(valid["eval"][near])
        rows["selected"] = rows["eval"] == self.selected_eval
        M = self.injury.moments(self._X(rows))
        out = rows[["eval", "f1", "f2", "on_pareto", "near_optimal", "selected", *self.names]]
        out = out.assign(**{c: M[:, j] for j, c in enumerate(self._moment_columns())})
        out.insert(3, "delta_f1", out["f1"] - best)
        atomic_write_csv(self.folder / files.NEAR_OPTIMAL, out.reset_index(drop=True))

    def _threshold(self) -> float:
        near = self._table(files.NEAR_OPTIMAL)
        return float(near["f1"].min()) + self.settings.delta_f1

    def _fits(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """f1 (NaN where a configuration failed) and f2 of designs X, from the evaluator."""
        F, metrics = self.evaluator.evaluate(X)
        penalty = self.run.settings.objectives.penalty
        nrms = np.column_stack([metrics[f"{c}_nrms"].to_numpy() for c in self.configurations])
        failed = (nrms >= penalty).any(axis=1)
        return np.where(failed, np.nan, F[:, 0]), np.where(failed, np.nan, F[:, 1])

    def stage_near_optimal_walk(self) -> None:
        s = self.settings
        space = self.run.study.space
        near = self._table(files.NEAR_OPTIMAL)
        near = near[near["near_optimal"]]
        threshold = self._threshold()
        rng = np.random.default_rng(s.seed)
        pick = rng.choice(len(near), s.walk_chains, replace=len(near) < s.walk_chains)
        starts = (self._X(near.iloc[np.sort(pick)]) - space.lower) / (space.upper - space.lower)

        def inside(U: np.ndarray) -> np.ndarray:
            f1 = self._fits(space.lower + U * (space.upper - space.lower))[0]
            return np.isfinite(f1) & (f1 <= threshold)

        U = walk(
            starts,
            inside,
            n_steps=s.walk_steps,
            step0=s.walk_step,
            seed=s.seed,
            checkpoint=self.ckpt / "walk.npz",
            progress=self.progress,
        )
        X = space.lower + U * (space.upper - space.lower)
        f1, f2 = self._fits(X) if len(X) else (np.empty(0), np.empty(0))
        M = self.injury.moments(X)
        out = pd.DataFrame({"f1": f1, "f2": f2})
        out.insert(2, "delta_f1", out["f1"] - (threshold - s.delta_f1))
        out = pd.concat([out, pd.DataFrame(X, columns=self.names)], axis=1)
        out = out.assign(**{c: M[:, j] for j, c in enumerate(self._moment_columns())})
        atomic_write_csv(self.folder / files.NEAR_OPTIMAL_WALK, out)

    def _near_pool(self) -> pd.DataFrame:
        """The near-optimal set: evaluated designs within delta_f1 and the walks' designs."""
        near = self._table(files.NEAR_OPTIMAL)
        walked = self._table(files.NEAR_OPTIMAL_WALK)
        cols = [*self.names, *self._moment_columns()]
        return pd.concat([near.loc[near["near_optimal"], cols], walked[cols]], ignore_index=True)

    def stage_risk_target(self) -> None:
        targets = self._risk_targets()
        n = self.settings.risk_points
        X = np.repeat(self.x_selected[None, :], n, axis=0)
        per = {
            name: targets.loc[targets["configuration"] == name, "target_Nm"].to_numpy()
            for name in self.configurations
        }
        M = self.injury.moments(X, per)
        targets["injury_Nm"] = np.concatenate([M[:, j] for j in range(len(self.configurations))])
        targets["assumption"] = f"risk_spread = {self.settings.risk_spread}: {self.risk_source}"
        atomic_write_csv(self.folder / files.RISK_TARGET, targets)

    def _sobol_outputs(self, X: np.ndarray) -> np.ndarray:
        f1 = self._fits(X)[0]
        _, metrics = self.evaluator.evaluate(X)  # memoised: no second simulation
        penalty = self.run.settings.objectives.penalty
        nrms = np.column_stack([metrics[f"{c}_nrms"].to_numpy() for c in self.configurations])
        injury = self.injury.moments(X)
        return np.column_stack([f1, np.where(nrms >= penalty, np.nan, nrms), injury])

    def _sobol_stage(self, region_name: str) -> None:
        s = self.settings
        space = self.run.study.space
        if region_name == "bounds":
            region = Region("bounds", space.lower, space.upper, s.seed)
        else:
            lo, hi = neighbourhood_bounds(
                self.x_selected, space.lower, space.upper, s.neighbourhood
            )
            region = Region("neighbourhood", lo, hi, s.seed + 1)
        per_design = 2 * len(self.configurations)  # fit and injury simulation per configuration
        method = choose_method(
            s.sobol_method, s.sobol_n_base, len(self.names), per_design, s.sobol_budget
        )
        frame = sobol_region(
            region,
            self._sobol_outputs,
            output_names(self.configurations),
            self.names,
            SobolBudget(
                method=method,
                n_base=s.sobol_n_base,
                n_train=s.surrogate_n_train,
                surrogate_n_base=s.surrogate_n_base,
                n_bootstrap=s.sobol_bootstrap,
                confidence=s.sobol_confidence,
                block_rows=s.block_rows,
            ),
            simulations_per_design=per_design,
            checkpoint=self.ckpt / f"sobol_{region_name}.npz",
            progress=self.progress,
        )
        atomic_write_csv(self.ckpt / f"sobol_{region_name}.csv", frame)

    def stage_sobol_bounds(self) -> None:
        self._sobol_stage("bounds")

    def stage_sobol_neighbourhood(self) -> None:
        self._sobol_stage("neighbourhood")

    def _selected_rows(self, run_dir: Path) -> tuple[pd.DataFrame, dict[str, Any]]:
        other = open_run(run_dir)
        sel = other.require_selected()
        row = {"eval": int(sel["eval"]), "f1": float(sel["f1"]), "f2": float(sel["f2"])}
        row |= {n: float(sel["variables"][n]) for n in self.names}
        return pd.DataFrame([row]), sel

    def _calibrations(self, label: str, runs: list[tuple[str, Callable[[], Path]]]) -> pd.DataFrame:
        """Run (or keep) each calibration, then the injury moments of their selected designs."""
        frames = []
        for i, (name, make) in enumerate(runs):
            self.progress(f"{label} {i + 1}/{len(runs)} ({name})", force=True)
            run_dir = make()
            frame, _ = self._selected_rows(run_dir)
            frame.insert(0, "run_dir", str(run_dir))
            frame.insert(0, label, name)
            frames.append(frame)
        table = pd.concat(frames, ignore_index=True)
        M = self.injury.moments(self._X(table))
        return table.assign(**{c: M[:, j] for j, c in enumerate(self._moment_columns())})

    def stage_seeds(self) -> None:
        seeds = seed_list(self.run.settings.seed, self.reused_seeds, self.settings.seeds)
        reused = dict(zip(self.reused_seeds, self.reuse, strict=True))
        self.evaluator.close()  # the driver's calibrations open their own backends
        folder = self.folder / files.SEED_RUNS
        runs: list[tuple[str, Callable[[], Path]]] = []
        for seed in seeds:
            if seed == self.run.settings.seed:
                runs.append((str(seed), lambda: self.run.dir))
            elif seed in reused:
                runs.append((str(seed), lambda p=reused[seed]: p))
            else:
                runs.append(
                    (
                        str(seed),
                        lambda s=seed: calibrate(
                            self.run,
                            with_seed(self.run.settings, s),
                            folder / f"seed-{s}",
                            corridor_dir=self.run.config["corridor_dir"],
                            corridors_changed=False,
                            jobs=self.jobs,
                            scheduler=self.scheduler,
                            progress=Prefixed(self.progress, f"seed {s}: "),
                        ),
                    )
                )
        table = self._calibrations("seed", runs)
        table.insert(
            1,
            "origin",
            [
                "analysed run"
                if int(s) == self.run.settings.seed
                else "reused"
                if int(s) in reused
                else "new"
                for s in table["seed"]
            ],
        )
        atomic_write_csv(self.folder / files.SEEDS, table)

    def stage_corridor_scatter(self) -> None:
        s = self.settings
        draws = scatter_draws(
            self.run.study, s.corridor_scatter, s.corridor_samples, s.corridor_correlation, s.seed
        )
        self.evaluator.close()
        folder = self.folder / files.SCATTER_RUNS
        runs: list[tuple[str, Callable[[], Path]]] = [("mean", lambda: self.run.dir)]
        for draw, curves in draws.items():

            def make(draw: str = draw, curves: dict[str, np.ndarray] = curves) -> Path:
                corridors = write_scatter_corridors(
                    self.run.study, curves, folder / draw / "corridors"
                )
                return calibrate(
                    self.run,
                    self.run.settings,
                    folder / draw / "run",
                    corridor_dir=corridors,
                    corridors_changed=True,
                    jobs=self.jobs,
                    scheduler=self.scheduler,
                    progress=Prefixed(self.progress, f"corridors {draw}: "),
                )

            runs.append((draw, make))
        table = self._calibrations("draw", runs)
        table["assumption"] = f"corridor_scatter = {s.corridor_scatter}: {CORRIDOR_SCATTER_SOURCE}"
        atomic_write_csv(self.folder / files.CORRIDOR_SCATTER, table)

    def _combined_pool(self) -> tuple[np.ndarray, np.ndarray]:
        """Designs of the near-optimal, seed and corridor sources, each source weighing 1/3."""
        near = self._near_pool()
        cap = self.settings.combined_max_designs
        if len(near) > cap:
            pick = np.random.default_rng(self.settings.seed).choice(len(near), cap, replace=False)
            near = near.iloc[np.sort(pick)]
        pools = [self._X(near), self._X(self._table(files.SEEDS))]
        pools.append(self._X(self._table(files.CORRIDOR_SCATTER)))
        pools = [p for p in pools if len(p)]
        X = np.concatenate(pools)
        w = np.concatenate([np.full(len(p), 1.0 / (len(p) * len(pools))) for p in pools])
        return X, w

    def stage_combined(self) -> None:
        X, w = self._combined_pool()
        targets = self._risk_targets()
        n_risk = self.settings.risk_points
        big = np.repeat(X, n_risk, axis=0)
        per = {
            name: np.tile(
                targets.loc[targets["configuration"] == name, "target_Nm"].to_numpy(), len(X)
            )
            for name in self.configurations
        }
        M = self.injury.moments(big, per)
        weights = np.repeat(w, n_risk) / n_risk
        frame = pd.DataFrame(M, columns=self._moment_columns())
        frame.insert(0, "weight", weights)
        nominal = pd.DataFrame(self.injury.moments(X), columns=self._moment_columns())
        nominal.insert(0, "weight", w)
        atomic_write_csv(self.ckpt / "calibration.csv", nominal)
        atomic_write_csv(self.ckpt / "combined.csv", frame)

    # ---------------------------------------------------------------- outputs
    def injury_spread(self) -> pd.DataFrame:
        cols = self._moment_columns()
        near = self._table(files.NEAR_OPTIMAL)
        seeds = self._table(files.SEEDS)
        scatter = self._table(files.CORRIDOR_SCATTER)
        risk = self._table(files.RISK_TARGET)
        combined = pd.read_csv(self.ckpt / "combined.csv")
        calibration = pd.read_csv(self.ckpt / "calibration.csv")
        s = self.settings
        n_risk = s.risk_points
        risk_matrix = np.column_stack(
            [
                risk.loc[risk["configuration"] == c, "injury_Nm"].to_numpy()
                for c in self.configurations
            ]
        )
        sources = [
            (
                "pareto",
                near.loc[near["on_pareto"], cols].to_numpy(float),
                None,
                "every Pareto member of the run (including fits well above the best f1)",
            ),
            (
                "near_optimal",
                near.loc[near["near_optimal"], cols].to_numpy(float),
                None,
                f"every evaluated design with f1 <= best f1 + {s.delta_f1:g}",
            ),
            (
                "near_optimal_walk",
                self._table(files.NEAR_OPTIMAL_WALK)[cols].to_numpy(float),
                None,
                f"designs kept by {s.walk_chains} random walks of {s.walk_steps} steps inside "
                f"f1 <= best f1 + {s.delta_f1:g} (an explored set, not a distribution)",
            ),
            (
                "seeds",
                seeds[cols].to_numpy(float),
                None,
                f"selected designs of {len(seeds)} calibrations of different seeds",
            ),
            (
                "corridor_scatter",
                scatter[cols].to_numpy(float),
                None,
                f"selected designs of fits to the mean corridor and to "
                f"{len(scatter) - 1} corridor(s) drawn from the band ({s.corridor_scatter})",
            ),
            (
                "risk_target",
                risk_matrix,
                None,
                f"the selected design at {n_risk} equiprobable 50%-risk targets "
                f"(normal, risk_spread = {s.risk_spread}; assumption)",
            ),
            (
                "calibration",
                calibration[cols].to_numpy(float),
                calibration["weight"].to_numpy(float),
                "near-optimal set (evaluated and walked), seeds and corridor scatter (1/3 "
                "weight each) at the nominal 50%-risk target: the calibration's share",
            ),
            (
                "combined",
                combined[cols].to_numpy(float),
                combined["weight"].to_numpy(float),
                "near-optimal set (evaluated and walked), seeds and corridor scatter (1/3 "
                f"weight each), every design at each of the {n_risk} risk targets",
            ),
        ]
        rows = []
        for source, M, w, text in sources:
            rows += spread_rows(source, M, self.configurations, weights=w, description=text)
        selected = near.loc[near["selected"], cols]
        sel = {
            c: float(selected[f"{c}_injury_Nm"].iloc[0]) if len(selected) else math.nan
            for c in self.configurations
        }
        names = self.run.study.space.restraints
        restraint = {n: names[k] for n, k in self.injury.restraint.items()}
        return spread_table(rows, selected=sel, restraint=restraint, paper=PAPER_INJURY_MOMENTS_NM)

    def sobol_table(self) -> pd.DataFrame:
        return pd.concat(
            [pd.read_csv(self.ckpt / f"sobol_{r}.csv") for r in ("bounds", "neighbourhood")],
            ignore_index=True,
        )

    def identifiability_table(self, sobol: pd.DataFrame) -> pd.DataFrame:
        space = self.run.study.space
        return identifiability(
            Variables(self.names, [space.units(n) for n in self.names], space.lower, space.upper),
            self.x_selected,
            sobol,
            self._X(self._near_pool()),
            self._X(self._table(files.SEEDS)),
            self.configurations,
            st_threshold=self.settings.st_threshold,
            spread_threshold=self.settings.spread_threshold,
            truth=self.truth,
        )

    def write_outputs(self) -> UncertaintyResult:
        spread = self.injury_spread()
        sobol = self.sobol_table()
        ident = self.identifiability_table(sobol)
        atomic_write_csv(self.folder / files.INJURY_SPREAD, spread)
        atomic_write_csv(self.folder / files.SOBOL, sobol)
        atomic_write_csv(self.folder / files.IDENTIFIABILITY, ident)
        self.write_plots(spread, sobol)
        seeds = self._table(files.SEEDS)
        manifest = {
            "pedopt": __version__,
            "run": str(self.run.dir),
            "segment": self.run.segment,
            "profile": self.settings.profile,
            "seed": self.settings.seed,
            "parallel": {"jobs": self.jobs, "scheduler": self.scheduler},
            "timings_s": self.timings,
            "sobol": summary(sobol),
            "seeds": {
                "seeds": [int(s) for s in seeds["seed"]],
                "f1_min": float(seeds["f1"].min()),
                "f1_max": float(seeds["f1"].max()),
            },
            "combined_sources": list(files.COMBINED_SOURCES),
            "risk_curves": self.injury.curve_source,
            "risk_target_assumption": self.risk_source,
            "corridor_scatter_assumption": CORRIDOR_SCATTER_SOURCE,
            "provenance": {n: c.provenance for n, c in self.run.study.corridors.items()},
        }
        atomic_write_json(self.folder / files.MANIFEST, manifest)
        return UncertaintyResult(self.folder, spread, sobol, ident, manifest)

    def write_plots(self, spread: pd.DataFrame, sobol: pd.DataFrame) -> None:
        corridors = list(self.run.study.corridors.values())
        banner = plotting.provenance_banner(corridors)
        order = [c.name for c in plotting.anatomical(corridors)]
        near = self._table(files.NEAR_OPTIMAL)
        space = self.run.study.space
        plotting.save(
            plotting.plot_injury_intervals(spread, order, banner=banner),
            self.folder / files.PLOT_INTERVALS,
        )
        plotting.save(
            plotting.plot_injury_vs_f1(
                near,
                order,
                delta_f1=self.settings.delta_f1,
                walked=self._table(files.NEAR_OPTIMAL_WALK),
                banner=banner,
            ),
            self.folder / files.PLOT_VS_F1,
        )
        plotting.save(
            plotting.plot_sobol(sobol, self.names, banner=banner),
            self.folder / files.PLOT_SOBOL,
        )

        def unit(X: np.ndarray) -> np.ndarray:
            return (X - space.lower) / (space.upper - space.lower)

        groups = {
            "near-optimal set (evaluated and walked)": unit(self._X(self._near_pool())),
            "seeds (selected)": unit(self._X(self._table(files.SEEDS))),
            "corridor scatter (selected)": unit(self._X(self._table(files.CORRIDOR_SCATTER))),
        }
        plotting.save(
            plotting.plot_parameter_spread(
                self.names,
                groups,
                unit(self.x_selected[None, :])[0],
                truth=None if self.truth is None else unit(self.truth[None, :])[0],
                banner=banner,
            ),
            self.folder / files.PLOT_SPREAD,
        )


def run_uncertainty(  # noqa: PLR0913 - one keyword per option of `pedopt uncertainty`
    run_dir: str | os.PathLike,
    settings: UncertaintySettings | None = None,
    *,
    profile: str = "default",
    jobs: int = 1,
    scheduler: str | None = None,
    reuse: Sequence[str | os.PathLike] = (),
    resume: bool = False,
    truth: str | os.PathLike | None = None,
    corridor_dir: str | os.PathLike | None = None,
    progress: Callable[..., None] | None = None,
    on_stage: Callable[[str], None] | None = None,
) -> UncertaintyResult:
    """Analyse finished run ``run_dir`` into ``run_dir/uncertainty/`` (module docstring).

    The run's report is not rewritten here (``pedopt.report.write_report`` reads the
    analysis folder when called afterwards).

    ``settings`` default to ``profile``'s with the run's seed. With ``resume`` an existing
    analysis of the same settings continues from its last finished stage (or block);
    without it an existing analysis is refused. ``on_stage(stage)`` is called after each
    stage's checkpoint is written.
    """
    run = open_run(run_dir, corridor_dir=corridor_dir)
    failure_scatter(run.study)  # refused before any work when nothing states it
    run.require_selected()
    if settings is None:
        settings = uncertainty_settings(profile, run.settings.seed)
    analysis = Analysis(
        run,
        settings,
        jobs=jobs,
        scheduler=scheduler,
        reuse=reuse,
        truth=truth,
        progress=progress,
        on_stage=on_stage,
    )
    analysis.open(resume)
    return analysis.execute()


def load_settings_of(folder: str | os.PathLike) -> UncertaintySettings:
    """The settings an existing analysis folder was made with."""
    return settings_from_dict(json.loads((Path(folder) / files.CONFIG).read_text())["settings"])


__all__ = ["STAGES", "Analysis", "Progress", "UncertaintyResult", "read_truth", "run_uncertainty"]
