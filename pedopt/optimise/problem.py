"""The calibration as a pymoo problem: decision variables in, two objectives out."""

from __future__ import annotations

from typing import Any

import numpy as np
from pymoo.core.problem import Problem

from pedopt.optimise.evaluate import Evaluator


class CalibrationProblem(Problem):
    """Vectorised: ``_evaluate`` scores the whole population in batched simulations."""

    def __init__(self, evaluator: Evaluator) -> None:
        space = evaluator.study.space
        super().__init__(n_var=space.n_var, n_obj=2, xl=space.lower.copy(), xu=space.upper.copy())
        self.evaluator: Evaluator | None = evaluator

    def _evaluate(self, X: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
        if self.evaluator is None:
            raise RuntimeError("CalibrationProblem has no evaluator attached (after unpickling)")
        out["F"] = self.evaluator.evaluate(np.clip(X, self.xl, self.xu))[0]

    def __getstate__(self) -> dict[str, Any]:
        # Checkpoints store the algorithm; the evaluator (study, logs) is saved separately.
        state = self.__dict__.copy()
        state["evaluator"] = None
        return state
