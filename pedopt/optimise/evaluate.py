"""The evaluation layer: designs in, objectives and per-configuration metrics out.

Each call simulates the uncached designs for every configuration, in chunks of
the batched simulator sent to joblib workers (``jobs > 1``). A design's result
does not depend on the batch it ran in, so any chunking and any worker count
give identical numbers. Results are memoised by the exact design vector, which
also lets NSGA-II take the DOE designs as already evaluated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from joblib import Parallel, delayed

from pedopt.corridors import Corridor
from pedopt.model.space import ParameterSpace
from pedopt.objectives import ObjectiveSettings, combine, configuration_metrics
from pedopt.sim.rig import Rig
from pedopt.sim.simulate import SimOptions, simulate
from pedopt.study import Study

METRICS = ("nrms", "rms_Nm", "inside", "ratio_error", "status")


def simulate_chunk(
    rig: Rig,
    X: np.ndarray,
    space: ParameterSpace,
    options: SimOptions,
    corridor: Corridor,
    settings: ObjectiveSettings,
    single_thread: bool,
) -> dict[str, np.ndarray]:
    """Simulate designs X on one rig and score them (runs inside a worker)."""
    if single_thread:
        try:  # one numba thread per worker: the workers already fill the cores
            import numba

            numba.set_num_threads(1)
        except ImportError:  # pragma: no cover
            pass
    result = simulate(rig, space.decode(X, check_bounds=False), options)
    metrics = configuration_metrics(result, corridor, settings)
    return {k: metrics[k] for k in METRICS}


def chunk_bounds(n: int, n_chunks: int) -> list[tuple[int, int]]:
    """Split n rows into at most n_chunks contiguous, nearly equal chunks."""
    n_chunks = max(1, min(n_chunks, n))
    edges = np.linspace(0, n, n_chunks + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


@dataclass
class Evaluator:
    """Scores designs of one study; remembers every design it has evaluated."""

    study: Study
    settings: ObjectiveSettings
    options: dict[str, SimOptions]
    jobs: int = 1
    log_X: list[np.ndarray] = field(default_factory=list)
    log_F: list[np.ndarray] = field(default_factory=list)
    log_metrics: list[pd.DataFrame] = field(default_factory=list)
    _cache: dict[bytes, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (isinstance(self.jobs, int) and self.jobs >= 1):
            raise ValueError(f"jobs = {self.jobs!r}; expected a positive integer")

    @property
    def n_evaluated(self) -> int:
        return len(self._cache)

    def _simulate(self, X: np.ndarray) -> tuple[np.ndarray, pd.DataFrame]:
        names = self.study.configurations
        tasks = []
        bounds = chunk_bounds(len(X), self.jobs)
        for name in names:
            for a, b in bounds:
                tasks.append((name, a, b))
        call = [
            delayed(simulate_chunk)(
                self.study.rigs[name],
                X[a:b],
                self.study.space,
                self.options[name],
                self.study.corridors[name],
                self.settings,
                self.jobs > 1,
            )
            for name, a, b in tasks
        ]
        if self.jobs == 1:
            outputs = [f(*args, **kw) for f, args, kw in call]
        else:
            outputs = Parallel(n_jobs=self.jobs, backend="loky")(call)
        per_config: dict[str, dict[str, np.ndarray]] = {
            n: {k: np.empty(len(X)) for k in METRICS} for n in names
        }
        for (name, a, b), out in zip(tasks, outputs, strict=True):
            for k in METRICS:
                per_config[name][k][a:b] = out[k]
        F = combine(per_config)
        columns = {f"{n}_{k}": per_config[n][k] for n in names for k in METRICS}
        return F, pd.DataFrame(columns)

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, pd.DataFrame]:
        """Objectives (N, 2) and per-configuration metrics of designs X (N, n_var)."""
        X = self.study.space.check(X)
        keys = [row.tobytes() for row in X]
        new_rows = []
        seen: dict[bytes, int] = {}
        for i, key in enumerate(keys):
            if key not in self._cache and key not in seen:
                seen[key] = i
                new_rows.append(i)
        if new_rows:
            F_new, m_new = self._simulate(X[new_rows])
            for j, i in enumerate(new_rows):
                self._cache[keys[i]] = len(self.log_X)
                self.log_X.append(X[i].copy())
                self.log_F.append(F_new[j])
                self.log_metrics.append(m_new.iloc[[j]])
        index = [self._cache[k] for k in keys]
        F = np.array([self.log_F[i] for i in index]).reshape(len(X), 2)
        metrics = pd.concat([self.log_metrics[i] for i in index], ignore_index=True)
        return F, metrics

    def preload(self, X: np.ndarray, F: np.ndarray, metrics: pd.DataFrame) -> None:
        """Re-enter past evaluations (resume) in their original order."""
        for i in range(len(X)):
            key = np.asarray(X[i], dtype=float).tobytes()
            if key in self._cache:
                continue
            self._cache[key] = len(self.log_X)
            self.log_X.append(np.asarray(X[i], dtype=float).copy())
            self.log_F.append(np.asarray(F[i], dtype=float))
            self.log_metrics.append(metrics.iloc[[i]].reset_index(drop=True))

    def table(self) -> pd.DataFrame:
        """Every design evaluated so far, in evaluation order."""
        if not self.log_X:
            return pd.DataFrame(columns=[*self.study.space.names, "f1", "f2"])
        frame = pd.DataFrame(np.array(self.log_X), columns=self.study.space.names)
        F = np.array(self.log_F)
        frame.insert(0, "eval", np.arange(len(frame)))
        frame["f1"] = F[:, 0]
        frame["f2"] = F[:, 1]
        metrics = pd.concat(self.log_metrics, ignore_index=True)
        return pd.concat([frame, metrics], axis=1)
