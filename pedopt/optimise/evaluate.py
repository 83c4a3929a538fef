"""The evaluation layer: designs in, objectives and per-configuration metrics out.

Each call simulates the uncached designs for every configuration, in chunks of
the batched simulator: in this process, in local loky processes (``jobs > 1``)
or on a Dask cluster (``scheduler``); :mod:`pedopt.parallel` holds the backends
and the rule that sizes the chunks (per-task overhead under 10% of the task's
simulation time). A design's result does not depend on the batch it ran in, so
any chunking, backend and worker count give bitwise identical numbers. Results
are memoised by the exact design vector, which also lets NSGA-II take the DOE
designs as already evaluated.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from pedopt.corridors import Corridor
from pedopt.errors import UserError
from pedopt.model.space import ParameterSpace
from pedopt.objectives import METRICS as METRICS  # re-exported for the driver
from pedopt.objectives import ObjectiveSettings, combine, configuration_metrics, metric_names
from pedopt.parallel import (
    CONNECT_TIMEOUT_S,
    DEFAULT_PER_DESIGN_S,
    MAX_OVERHEAD,
    Backend,
    check_backend,
    measure_overhead,
    open_backend,
    plan_chunks,
    timed,
)
from pedopt.sim.rig import Rig
from pedopt.sim.simulate import simulate
from pedopt.sim.types import SimOptions
from pedopt.study import Study

SIMULATOR_S, OBJECTIVES_S = "simulator_s", "objectives_s"
"""Keys of a task's seconds in the simulator and in the objectives, beside its metrics."""


def simulate_chunk(
    rig: Rig,
    X: np.ndarray,
    space: ParameterSpace,
    options: SimOptions,
    corridor: Corridor,
    settings: ObjectiveSettings,
    single_thread: bool,
) -> dict[str, Any]:
    """Simulate designs X on one rig and score them (runs inside a worker).

    Returns the metrics (arrays) and the seconds spent in the simulator and in the
    objectives (:data:`SIMULATOR_S`, :data:`OBJECTIVES_S`).
    """
    if single_thread:
        try:  # one numba thread per worker: the workers already fill the cores
            import numba

            numba.set_num_threads(1)
        except ImportError:  # pragma: no cover
            pass
    t0 = time.perf_counter()
    result = simulate(rig, space.decode(X, check_bounds=False), options)
    t1 = time.perf_counter()
    metrics = configuration_metrics(result, corridor, settings)
    out: dict[str, Any] = {k: metrics[k] for k in metric_names(settings)}
    # where the task's time went: the evaluator sums these into its call records
    out[SIMULATOR_S] = t1 - t0
    out[OBJECTIVES_S] = time.perf_counter() - t1
    return out


def chunk_bounds(n: int, n_chunks: int) -> list[tuple[int, int]]:
    """Split n rows into at most n_chunks contiguous, nearly equal chunks."""
    n_chunks = max(1, min(n_chunks, n))
    edges = np.linspace(0, n, n_chunks + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


@dataclass
class Evaluator:
    """Scores designs of one study; remembers every design it has evaluated.

    ``jobs > 1`` runs the chunks in local loky processes, ``scheduler`` (``local:N``
    or ``tcp://HOST:PORT``) on Dask; both are validated here, and the workers are
    started on the first evaluation (or by :meth:`start`); ``connect_timeout`` bounds
    the wait for a ``tcp://`` scheduler. ``chunk_size`` fixes the designs per task
    (default: the adaptive rule of :mod:`pedopt.parallel`). ``dispatch`` records,
    per call, the chunk sizes, wall and simulation time and the overhead fraction.
    """

    study: Study
    settings: ObjectiveSettings
    options: dict[str, SimOptions]
    jobs: int = 1
    scheduler: str | None = None
    chunk_size: int | None = None
    connect_timeout: float = CONNECT_TIMEOUT_S
    log_X: list[np.ndarray] = field(default_factory=list)
    log_F: list[np.ndarray] = field(default_factory=list)
    log_metrics: list[np.ndarray] = field(default_factory=list)  # rows, metric_columns
    dispatch: list[dict[str, Any]] = field(default_factory=list)
    _cache: dict[bytes, int] = field(default_factory=dict)
    _backend: Backend | None = field(default=None, init=False, repr=False)
    _task_overhead_s: float | None = field(default=None, init=False, repr=False)
    _per_design_s: float | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        check_backend(self.jobs, self.scheduler, self.connect_timeout)
        cs = self.chunk_size
        if cs is not None and (isinstance(cs, bool) or not isinstance(cs, int) or cs < 1):
            raise UserError(f"chunk_size = {cs!r}; expected a positive integer or None (adaptive)")

    @property
    def n_evaluated(self) -> int:
        return len(self._cache)

    @property
    def metric_columns(self) -> list[str]:
        """Per-configuration metric columns, in the order of each logged metrics row."""
        return [f"{n}_{k}" for n in self.study.configurations for k in metric_names(self.settings)]

    # ---------------------------------------------------------------- workers
    @property
    def backend(self) -> Backend:
        """The backend, started (and its per-task overhead measured) on first use."""
        if self._backend is None:
            backend = open_backend(self.jobs, self.scheduler, self.connect_timeout)
            try:
                name = self.study.configurations[0]
                # the payload of a real task: rig, space, options, ... and a typical chunk
                X = np.repeat(self.study.space.lower[None, :], 8, axis=0)
                self._task_overhead_s = measure_overhead(backend, self._task_args(name, X)[1:])
            except BaseException:
                backend.close()
                raise
            self._backend = backend
        return self._backend

    def start(self) -> None:
        """Start the backend now, so that an unreachable cluster fails before any work."""
        _ = self.backend

    def close(self) -> None:
        """Release the backend: the Dask client and any LocalCluster started for it.

        loky's process pool belongs to joblib, which keeps it for reuse.
        """
        if self._backend is not None:
            self._backend.close()
            self._backend = None

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        # a live Client or process pool does not travel; the next use starts a new one
        state = self.__dict__.copy()
        state["_backend"] = None
        return state

    def _task_args(self, name: str, X: np.ndarray) -> tuple[Any, ...]:
        # simulate_chunk is looked up on each call, not bound at import, so tests can wrap it
        return (
            simulate_chunk,
            self.study.rigs[name],
            X,
            self.study.space,
            self.options[name],
            self.study.corridors[name],
            self.settings,
            self.jobs > 1 or self.scheduler is not None,
        )

    def _bounds(self, n: int, backend: Backend) -> list[tuple[int, int]]:
        if self.chunk_size is not None:
            return [(a, min(a + self.chunk_size, n)) for a in range(0, n, self.chunk_size)]
        if backend.in_process:
            return [(0, n)]
        k = plan_chunks(
            n,
            len(self.study.configurations),
            backend.slots(),
            self._task_overhead_s or 0.0,
            self._per_design_s or DEFAULT_PER_DESIGN_S,
        )
        return chunk_bounds(n, k)

    def _simulate(self, X: np.ndarray) -> tuple[np.ndarray, pd.DataFrame]:
        names = self.study.configurations
        backend = self.backend
        bounds = self._bounds(len(X), backend)
        tasks = [(name, a, b) for name in names for a, b in bounds]
        calls = [self._task_args(name, X[a:b]) for name, a, b in tasks]
        slots = backend.slots()
        t0 = time.perf_counter()
        outputs = backend.map(timed, calls)
        wall = time.perf_counter() - t0
        metrics = metric_names(self.settings)
        per_config: dict[str, dict[str, np.ndarray]] = {
            n: {k: np.empty(len(X)) for k in metrics} for n in names
        }
        for (name, a, b), (out, _) in zip(tasks, outputs, strict=True):
            for k in metrics:
                per_config[name][k][a:b] = out[k]
        self._record(
            tasks,
            [s for _, s in outputs],
            wall,
            slots,
            (
                sum(out[SIMULATOR_S] for out, _ in outputs),
                sum(out[OBJECTIVES_S] for out, _ in outputs),
            ),
        )
        F = combine(per_config, self.settings)
        columns = {f"{n}_{k}": per_config[n][k] for n in names for k in metrics}
        return F, pd.DataFrame(columns, columns=self.metric_columns)

    def _record(
        self,
        tasks: list[tuple[str, int, int]],
        seconds: list[float],
        wall: float,
        slots: int,
        split: tuple[float, float],
    ) -> None:
        sizes = np.array([b - a for _, a, b in tasks])
        compute = float(sum(seconds))
        # median: the first task in a fresh worker also pays imports and numba cache loading
        self._per_design_s = float(np.median(np.asarray(seconds) / sizes))
        busy = wall * min(slots, len(tasks))
        self.dispatch.append(
            {
                "designs": int(sizes.sum() // len(self.study.configurations)),
                "tasks": len(tasks),
                "chunk_min": int(sizes.min()),
                "chunk_max": int(sizes.max()),
                "wall_s": round(wall, 6),
                "simulate_s": round(compute, 6),
                # of it, in the simulator and in the objectives (the rest: task overhead)
                SIMULATOR_S: round(split[0], 6),
                OBJECTIVES_S: round(split[1], 6),
                # worker-slot time not spent simulating: dispatch, transfer, idle tail
                "overhead_fraction": round(max(0.0, 1.0 - compute / busy), 4) if busy else 0.0,
            }
        )

    def parallel_summary(self) -> dict[str, Any]:
        """Backend, measured per-task overhead and the chunking of every call (manifest)."""
        if self._backend is not None:
            info = self._backend.describe()
        elif self.scheduler is not None:
            info = {"backend": "dask", "scheduler": self.scheduler}
        else:
            info = {"backend": "loky" if self.jobs > 1 else "serial", "workers": self.jobs}
        return info | {
            "chunking": "adaptive" if self.chunk_size is None else f"fixed {self.chunk_size}",
            "max_overhead_fraction": MAX_OVERHEAD,
            "task_overhead_s": self._task_overhead_s,
            "per_design_s": self._per_design_s,
            "calls": self.dispatch,
        }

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
            rows = m_new.to_numpy(dtype=float)
            for j, i in enumerate(new_rows):
                self._cache[keys[i]] = len(self.log_X)
                self.log_X.append(X[i].copy())
                self.log_F.append(F_new[j])
                self.log_metrics.append(rows[j])
        index = [self._cache[k] for k in keys]
        F = np.array([self.log_F[i] for i in index]).reshape(len(X), 2)
        metrics = pd.DataFrame(
            np.array([self.log_metrics[i] for i in index]).reshape(len(X), -1),
            columns=self.metric_columns,
        )
        return F, metrics

    def preload(self, X: np.ndarray, F: np.ndarray, metrics: pd.DataFrame) -> None:
        """Re-enter past evaluations (resume) in their original order."""
        rows = metrics[self.metric_columns].to_numpy(dtype=float)
        for i in range(len(X)):
            key = np.asarray(X[i], dtype=float).tobytes()
            if key in self._cache:
                continue
            self._cache[key] = len(self.log_X)
            self.log_X.append(np.asarray(X[i], dtype=float).copy())
            self.log_F.append(np.asarray(F[i], dtype=float))
            self.log_metrics.append(rows[i])

    def table(self) -> pd.DataFrame:
        """Every design evaluated so far, in evaluation order."""
        if not self.log_X:
            return pd.DataFrame(columns=[*self.study.space.names, "f1", "f2"])
        frame = pd.DataFrame(np.array(self.log_X), columns=self.study.space.names)
        F = np.array(self.log_F)
        frame.insert(0, "eval", np.arange(len(frame)))
        frame["f1"] = F[:, 0]
        frame["f2"] = F[:, 1]
        metrics = pd.DataFrame(np.array(self.log_metrics), columns=self.metric_columns)
        return pd.concat([frame, metrics], axis=1)
