"""Injury moments of any designs at any 50%-risk targets, batched on the parallel backends.

The criterion is :mod:`pedopt.injury`'s (the moment of the restraint nearest the ram when
the segment moment first reaches the target), read the same way from the simulator's stop
values; :func:`pedopt.injury.compute_injury` does it for a run's own designs, this module
for design matrices (near-optimal sets, Sobol' samples) with a target per design. Each
configuration's designs go to the backend of ``--jobs``/``--scheduler`` in chunks sized by
:func:`pedopt.parallel.plan_chunks`; a design's result does not depend on its chunk.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from pedopt.injury import (
    DEFAULT_TRAVEL_FACTOR,
    RiskCurve,
    criterion_restraint,
    injury_options,
    load_risk_curves,
)
from pedopt.model.space import ParameterSpace
from pedopt.optimise.evaluate import chunk_bounds
from pedopt.parallel import (
    DEFAULT_PER_DESIGN_S,
    Backend,
    measure_overhead,
    plan_chunks,
    timed,
)
from pedopt.rundir import RunData
from pedopt.sim.rig import Rig
from pedopt.sim.simulate import simulate
from pedopt.sim.types import STOPPED, SimOptions


def injury_chunk(
    rig: Rig,
    X: np.ndarray,
    space: ParameterSpace,
    options: SimOptions,
    restraint: int,
    single_thread: bool,
) -> np.ndarray:
    """Restraint moment magnitude at the stop of each design of ``X`` (NaN: not reached)."""
    if single_thread:
        try:  # one numba thread per worker: the workers already fill the cores
            import numba

            numba.set_num_threads(1)
        except ImportError:  # pragma: no cover
            pass
    res = simulate(rig, space.decode(X, check_bounds=False), options)
    total = np.asarray(res.stop["restraint_total"][:, restraint], dtype=float)
    reached = (np.asarray(res.status) == STOPPED) & np.isfinite(total)
    # as pedopt.injury: the criterion is a magnitude, turned by the sign of the total torque
    return np.where(reached, np.abs(total), np.nan)


class InjuryMoments:
    """Injury moments of a run's study, per configuration, on a backend.

    ``host`` provides the backend as its ``backend`` attribute (an
    :class:`pedopt.optimise.evaluate.Evaluator`, which starts it on first use and may close
    it in between, e.g. while the driver's calibrations hold their own). ``curves`` are the
    run's risk curves (``risk_curves.toml`` beside its corridors, or the built-in
    assumption); ``nominal`` the 50%-risk segment moments they give.
    """

    def __init__(
        self,
        run: RunData,
        host: Any,
        *,
        travel_factor: float = DEFAULT_TRAVEL_FACTOR,
    ) -> None:
        self.run = run
        self.host = host
        self.curves: dict[str, RiskCurve]
        self.curves, self.curve_source = load_risk_curves(run.study.corridors)
        self.options = injury_options(run, self.curves, travel_factor=travel_factor)
        self.nominal = {n: float(o.stop_moment) for n, o in self.options.items()}
        # the restraint pedopt injury judges (the paper's rule, else the nearest the ram)
        self.restraint = {
            name: run.study.space.restraints.index(
                criterion_restraint(run.study.rigs[name], c.location)
            )
            for name, c in run.study.corridors.items()
        }
        self._overhead_s: float | None = None
        self._measured_on: Backend | None = None
        self._per_design_s = DEFAULT_PER_DESIGN_S
        self.simulations = 0

    @property
    def configurations(self) -> list[str]:
        return self.run.study.configurations

    @property
    def backend(self) -> Backend:
        return self.host.backend

    def _chunks(self, n: int) -> list[tuple[int, int]]:
        if self.backend.in_process:
            return [(0, n)]
        if self._overhead_s is None or self._measured_on is not self.backend:
            self._measured_on = self.backend
            name = self.configurations[0]
            X = np.repeat(self.run.study.space.lower[None, :], 8, axis=0)
            self._overhead_s = measure_overhead(self.backend, self._args(name, X, None)[1:])
        k = plan_chunks(
            n,
            len(self.configurations),
            self.backend.slots(),
            self._overhead_s,
            self._per_design_s,
        )
        return chunk_bounds(n, k)

    def _args(self, name: str, X: np.ndarray, targets: np.ndarray | None) -> tuple[Any, ...]:
        options = self.options[name]
        if targets is not None:
            options = dataclasses.replace(options, stop_moment=np.asarray(targets, dtype=float))
        return (
            injury_chunk,
            self.run.study.rigs[name],
            X,
            self.run.study.space,
            options,
            self.restraint[name],
            not self.backend.in_process,
        )

    def moments(self, X: np.ndarray, targets: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """Injury moments (n, C) of designs ``X`` (n, n_var), configurations in study order.

        ``targets`` maps a configuration to per-design 50%-risk segment moments (n,) in Nm;
        absent configurations use the nominal target. NaN where a design never reaches it.
        """
        X = self.run.study.space.check(X, check_bounds=False)
        n = len(X)
        out = np.full((n, len(self.configurations)), math.nan)
        if n == 0:
            return out
        bounds = self._chunks(n)
        tasks, calls = [], []
        for j, name in enumerate(self.configurations):
            t = None if targets is None or name not in targets else np.asarray(targets[name])
            if t is not None and t.shape != (n,):
                raise ValueError(f"targets[{name!r}] has shape {t.shape}; expected ({n},)")
            for a, b in bounds:
                tasks.append((j, a, b))
                calls.append(self._args(name, X[a:b], None if t is None else t[a:b]))
        results = self.backend.map(timed, calls)
        seconds = []
        for (j, a, b), (values, s) in zip(tasks, results, strict=True):
            out[a:b, j] = values
            seconds.append(s / (b - a))
        self._per_design_s = float(np.median(seconds))
        self.simulations += n * len(self.configurations)
        return out


def weighted_quantiles(values: Any, q: Any, weights: Any = None) -> np.ndarray:
    """Quantiles ``q`` of the finite ``values`` with ``weights`` (NaN when none is finite).

    The empirical CDF puts each value at ``(cumsum(w) - w / 2) / sum(w)`` and is
    interpolated linearly, clamped at the ends: with equal weights this is numpy's
    ``method="hazen"``.
    """
    v = np.asarray(values, dtype=float).reshape(-1)
    w = np.ones_like(v) if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if w.shape != v.shape:
        raise ValueError(f"weights have shape {w.shape}; expected {v.shape} like the values")
    keep = np.isfinite(v) & (w > 0)
    q = np.asarray(q, dtype=float)
    if not keep.any():
        return np.full(q.shape, math.nan)
    v, w = v[keep], w[keep]
    order = np.argsort(v, kind="stable")
    v, w = v[order], w[order]
    cdf = (np.cumsum(w) - w / 2) / w.sum()
    return np.interp(q, cdf, v)


__all__ = ["InjuryMoments", "injury_chunk", "weighted_quantiles"]
