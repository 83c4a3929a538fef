"""The NSGA-II stopping rules trigger exactly when documented.

README (Optimisation): the run stops at a generation cap or an evaluation cap,
or when the hypervolume grows by less than a tolerance over a window of
generations (``configs/optimise.toml``: relative growth over ``window``
generations; the evaluation cap counts the DOE and is never exceeded, so the
run stops when one more generation would pass it).

First on hand-written histories, then by running the driver's NSGA-II stage on
a cheap toy problem with a known trajectory: every generation after the first
evaluates ``n_offsprings`` new designs, the first re-scores the DOE designs
(already evaluated, so free).
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest
from pymoo.core.problem import Problem

from pedopt.optimise.driver import Progress, Run, _Interrupts
from pedopt.optimise.settings import load_settings, settings_from_dict


def _settings(**termination):
    table = load_settings("quick").to_dict()
    table.pop("profile")
    table["nsga2"].update(pop_size=8, n_offsprings=8)
    table["termination"].update(termination)
    return settings_from_dict(table, "stopping", "test_stopping")


def _judge(settings, hv, evaluations):
    """A run whose history holds one generation per hypervolume value."""
    run = object.__new__(Run)
    run.settings = settings
    run.history = [
        {"generation": g + 1, "hypervolume": v, "evaluations": evaluations}
        for g, v in enumerate(hv)
    ]
    run.evaluator = SimpleNamespace(n_evaluated=evaluations)
    return run._should_stop()


GROWING = [1.0 + 0.5 * g for g in range(40)]  # never stagnates


def test_generation_cap_stops_at_the_cap_and_not_before():
    s = _settings(max_generations=7, max_evaluations=10_000, window=3, hv_tolerance=1e-3)
    assert _judge(s, GROWING[:6], 100) == ""
    assert _judge(s, GROWING[:7], 100) == "max_generations (7)"


def test_evaluation_cap_is_never_passed():
    # 8 offspring per generation: stop once another generation would pass the cap
    s = _settings(max_generations=100, max_evaluations=100, window=3, hv_tolerance=1e-3)
    assert _judge(s, GROWING[:5], 92) == ""  # 92 + 8 = 100: one more fits exactly
    assert _judge(s, GROWING[:5], 93) == "max_evaluations (100)"  # 93 + 8 > 100


def test_hypervolume_stagnation_is_relative_growth_over_the_window():
    s = _settings(max_generations=100, max_evaluations=10_000, window=2, hv_tolerance=0.01)
    # compared: the last value with the one `window` generations earlier (1.5)
    assert _judge(s, [1.0, 1.5, 1.6, 1.516], 100) == ""  # grew 1.07 % > 1 %
    stop = _judge(s, [1.0, 1.5, 1.6, 1.514], 100)  # grew 0.93 % < 1 %
    assert stop == "hypervolume grew < 0.01 (relative) over 2 generations"
    # flat, but not yet a full window of generations to judge by
    assert _judge(s, [2.0, 2.0], 100) == ""
    assert _judge(s, [2.0, 2.0, 2.0], 100).startswith("hypervolume")
    # a fall counts as no growth
    assert _judge(s, [2.0, 2.0, 1.9], 100).startswith("hypervolume")


def test_first_rule_to_hold_is_the_reason():
    s = _settings(max_generations=3, max_evaluations=50, window=1, hv_tolerance=0.5)
    assert _judge(s, [1.0, 1.0, 1.0], 49) == "max_generations (3)"
    assert _judge(s, [1.0, 1.0], 49) == "max_evaluations (50)"
    assert _judge(s, [1.0, 1.0], 10).startswith("hypervolume")


# ------------------------------------------------------------------ the stage on a toy problem


class ToyEvaluator:
    """Memoising, logging stand-in for the driver's Evaluator (same n_evaluated and log_F)."""

    def __init__(self, objectives):
        self.objectives = objectives
        self.log_F: list[np.ndarray] = []
        self._seen: dict[bytes, int] = {}
        self.dispatch: list[dict] = []  # no simulator: no timed calls for the time estimate

    @property
    def n_evaluated(self) -> int:
        return len(self.log_F)

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        out = []
        for x in np.asarray(X, dtype=float):
            key = x.tobytes()
            if key not in self._seen:
                self._seen[key] = len(self.log_F)
                self.log_F.append(self.objectives(x))
            out.append(self.log_F[self._seen[key]])
        return np.array(out)


class ToyProblem(Problem):
    def __init__(self, evaluator: ToyEvaluator) -> None:
        super().__init__(n_var=2, n_obj=2, xl=0.0, xu=1.0)
        self.evaluator = evaluator

    def _evaluate(self, X, out, *args, **kwargs):
        out["F"] = self.evaluator.evaluate(X)


def zdt1_like(x):
    return np.array([0.4 * x[0], 0.9 * (1.0 - np.sqrt(x[0])) + 0.1 * x[1]])


def constant(x):
    return np.array([0.2, 0.5])


N_DOE = 12


class ToyRun(Run):
    """The driver's NSGA-II stage and stopping rules on a toy problem, no simulator."""

    def __init__(self, settings, objectives) -> None:
        self.settings = settings
        self.evaluator = ToyEvaluator(objectives)
        self.problem = ToyProblem(self.evaluator)
        self.study = SimpleNamespace(space=SimpleNamespace(n_var=2))
        doe_X = np.random.default_rng(1).random((N_DOE, 2))
        self.evaluator.evaluate(doe_X)  # the DOE stage's designs, already evaluated
        self.doe_state = SimpleNamespace(X=doe_X)
        self.history = []
        self.timings = {"doe_s": 0.0, "nsga2_s": 0.0, "io_s": 0.0}
        self.algorithm = None
        self.stage = "nsga2"
        self.stop_reason = ""
        self.progress = Progress("never")
        self.interrupts = _Interrupts()
        self._session_start = time.perf_counter()
        self._F = np.empty((0, 2))
        self._front = np.empty(0, dtype=np.intp)
        self.checkpoints = 0

    def save_checkpoint(self) -> None:
        self.checkpoints += 1


def _stage(objectives, **termination):
    run = ToyRun(_settings(**termination), objectives)
    run.run_nsga2_stage()
    return run


def test_stage_runs_exactly_max_generations():
    run = _stage(zdt1_like, max_generations=6, max_evaluations=10_000, window=50, hv_tolerance=0)
    assert [h["generation"] for h in run.history] == [1, 2, 3, 4, 5, 6]
    assert run.stop_reason == "max_generations (6)" and run.stage == "done"
    # generation 1 re-scores the DOE for free, each later one evaluates 8 new designs
    assert [h["evaluations"] for h in run.history] == [N_DOE + 8 * g for g in range(6)]
    assert run.checkpoints == 6  # one checkpoint per generation


def test_stage_stops_before_passing_the_evaluation_cap():
    # after generation g: 12 + 8 (g - 1) evaluations; g = 4 leaves 36, and 36 + 8 > 41
    run = _stage(zdt1_like, max_generations=100, max_evaluations=41, window=50, hv_tolerance=0)
    assert len(run.history) == 4 and run.evaluator.n_evaluated == 36
    assert run.stop_reason == "max_evaluations (41)"


def test_stage_stops_when_the_hypervolume_stops_growing():
    # every design scores (0.2, 0.5): the hypervolume is (0.5 - 0.2) (1.0 - 0.5) = 0.15
    # from generation 1, so growth over the 3-generation window is 0 at generation 4
    run = _stage(constant, max_generations=100, max_evaluations=10_000, window=3, hv_tolerance=0)
    assert [h["hypervolume"] for h in run.history] == pytest.approx([0.15] * 4)
    assert len(run.history) == 4
    assert run.stop_reason == "hypervolume grew < 0 (relative) over 3 generations"


def test_a_growing_front_is_not_stopped_by_the_hypervolume_rule():
    run = _stage(zdt1_like, max_generations=8, max_evaluations=10_000, window=2, hv_tolerance=0.01)
    hv = [h["hypervolume"] for h in run.history]
    assert len(hv) == 8 and run.stop_reason == "max_generations (8)"
    # it grew by more than 1 % over every 2-generation window of the run
    assert all(hv[i] - hv[i - 2] > 0.01 * hv[i - 2] for i in range(2, 8))
