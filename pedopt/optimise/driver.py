"""Run a calibration: Kriging-seeded DOE, then NSGA-II, checkpointed into a run directory.

Stages write ``checkpoint/`` after every DOE batch and every generation, so a
killed run resumed with ``--resume`` replays nothing and ends with the same
Pareto front as an uninterrupted one (the pymoo algorithm, its random
generator included, is pickled; the simulator is deterministic).
"""

from __future__ import annotations

import copy
import io
import json
import pickle
import platform
import shutil
import signal
import subprocess
import threading
import time
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import tomli_w
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.population import Population
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM

from pedopt import __version__
from pedopt.config import load_toml, repo_root
from pedopt.doe import DOEState, run_doe
from pedopt.errors import RunInterrupted, UserError
from pedopt.io import atomic_write_files, atomic_write_json, atomic_write_text, check_writable
from pedopt.numerics import resume_refusal
from pedopt.optimise.evaluate import METRICS, Evaluator
from pedopt.optimise.outputs import RunResult, write_outputs
from pedopt.optimise.problem import CalibrationProblem
from pedopt.optimise.progress import Progress, Status
from pedopt.optimise.select import extend_front, hypervolume
from pedopt.optimise.settings import OptimiseSettings
from pedopt.parallel import CONNECT_TIMEOUT_S, check_backend
from pedopt.rundir import (
    CHECKPOINT,
    CONFIG,
    MANIFEST,
    absolute_paths,
    config_differences,
    is_finished,
    resolved_config,
)
from pedopt.study import Study, load_study


class _Interrupts:
    """Ctrl-C (or SIGTERM) during a run: noted by a handler, acted on at the next safe point.

    A KeyboardInterrupt raised wherever the main thread happens to be could land
    between the files of a checkpoint (each file is atomic, the set is not): an
    algorithm saved at generation k + 1 beside a history of generation k resumes
    one generation off, to another front. So the first Ctrl-C only sets a flag,
    which the driver checks after each checkpoint; a second one stops at once,
    except while a checkpoint is being written (the previous checkpoint is then
    still the whole, consistent state). SIGTERM, which ``kill``, ``timeout``, a batch
    scheduler's time limit and ``docker stop`` send, is handled the same way: by
    default it ended the process on the spot, with no resume line, and could land
    between a checkpoint's renames.
    """

    def __init__(self) -> None:
        self.requested = False
        self.writing = False

    def _handler(self, signum: int, frame: Any) -> None:
        if self.requested and not self.writing:
            raise KeyboardInterrupt
        self.requested = True

    @contextmanager
    def installed(self) -> Iterator[_Interrupts]:
        if threading.current_thread() is not threading.main_thread():
            yield self  # signals reach only the main thread; nothing to install
            return
        previous = {n: signal.signal(n, self._handler) for n in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for n, handler in previous.items():
                signal.signal(n, handler)


def _json_bytes(obj: Any) -> bytes:
    """JSON as :func:`pedopt.io.atomic_write_json` writes it."""
    return (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode("utf-8")


def _git_revision() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=repo_root(),
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _versions() -> dict[str, str]:
    import joblib
    import numba
    import pymoo
    import scipy
    import sklearn

    return {
        "pedopt": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "scikit-learn": sklearn.__version__,
        "pymoo": pymoo.__version__,
        "pandas": pd.__version__,
        "joblib": joblib.__version__,
        "numba": numba.__version__,
    }


class Run:
    """A calibration run bound to its directory."""

    def __init__(
        self,
        study: Study,
        settings: OptimiseSettings,
        run_dir: Path,
        *,
        jobs: int = 1,
        scheduler: str | None = None,
        connect_timeout: float = CONNECT_TIMEOUT_S,
        progress: Progress | None = None,
    ) -> None:
        self.study = study
        self.settings = settings
        self.dir = run_dir
        self.progress = progress if progress is not None else Progress()
        self.evaluator = Evaluator(
            study,
            settings.objectives,
            {name: study.options_from_settings(name, settings) for name in study.configurations},
            jobs=jobs,
            scheduler=scheduler,
            connect_timeout=connect_timeout,
        )
        self.problem = CalibrationProblem(self.evaluator)
        self.history: list[dict[str, Any]] = []
        self.timings = {"doe_s": 0.0, "nsga2_s": 0.0, "io_s": 0.0}
        self.doe_state: DOEState | None = None
        self._doe_bytes: tuple[tuple[Any, ...], bytes] | None = None
        self._doe_on_disk: bytes | None = None  # doe_state.json as this session last wrote it
        # the evaluation rows already in the checkpoint, one file per save: [name, start, stop]
        self._chunks: list[list[Any]] = []
        # every evaluation's objectives and their front, grown at each generation
        self._F = np.empty((0, 2))
        self._front = np.empty(0, dtype=np.intp)
        self.algorithm: NSGA2 | None = None
        self.stage = "doe"
        self.stop_reason = ""
        self.interrupts = _Interrupts()
        self._checkpointed = ""  # the last checkpoint, in words (see where)
        self._session_start = time.perf_counter()

    @property
    def finished(self) -> bool:
        """The search is over and every output was written (a resume has nothing to do)."""
        return self.stage == "done" and is_finished(self.dir)

    @property
    def generation(self) -> int:
        return self.history[-1]["generation"] if self.history else 0

    def resume_point(self) -> str:
        """Where a resumed run carries on, in words."""
        n = self.evaluator.n_evaluated
        if self.stage == "done":
            return f"the search is complete ({n} evaluations); writing the outputs"
        if self.stage == "nsga2":
            return f"resuming at generation {self.generation + 1} ({n} evaluations)"
        if self.doe_state is None:
            return "starting the DOE (no checkpoint yet)"
        return f"resuming the DOE at batch {len(self.doe_state.q2_history)} ({n} evaluations)"

    def where(self) -> str:
        """The last checkpoint, in words (for the interruption message).

        Taken when that checkpoint was written or read: a second Ctrl-C stops in the
        middle of a generation, whose evaluations so far are not in it.
        """
        return self._checkpointed or "the start (no evaluation checkpointed yet)"

    def _state_in_words(self) -> str:
        n = self.evaluator.n_evaluated
        if self.stage == "nsga2" and self.history:
            return f"generation {self.generation} ({n} evaluations)"
        if self.doe_state is not None and self.stage in ("doe", "nsga2"):
            return f"DOE batch {len(self.doe_state.q2_history) - 1} ({n} evaluations)"
        return "the start (no evaluation checkpointed yet)"

    # ---------------------------------------------------------------- checkpoints
    @property
    def ckpt(self) -> Path:
        return self.dir / CHECKPOINT

    def _doe_json(self) -> bytes:
        """The DOE state as JSON; the same bytes again while it is unchanged (all through
        NSGA-II, whose every generation writes a checkpoint: encoding it was half the I/O)."""
        s = self.doe_state
        assert s is not None
        key = (len(s.q2_history), s.stop_reason, hash(s.X.tobytes()), hash(s.F.tobytes()))
        if self._doe_bytes is None or self._doe_bytes[0] != key:
            self._doe_bytes = (key, _json_bytes(s.to_dict()))
        return self._doe_bytes[1]

    def _evaluation_files(self) -> dict[Path, bytes]:
        """The rows evaluated since the last checkpoint, as a file of their own.

        Only new rows are written: rewriting every row at every generation made a
        default run's checkpoints write ~1 GB (6.7 MB x 150 generations). A file is named
        by its first row, so a file left by a save that did not complete is overwritten
        by the next one; ``state.json`` lists the files that belong to the checkpoint.
        """
        ev = self.evaluator
        start = self._chunks[-1][2] if self._chunks else 0
        stop = len(ev.log_X)
        if stop == start:
            return {}
        columns = ev.metric_columns
        buf = io.BytesIO()
        np.savez(
            buf,
            X=np.array(ev.log_X[start:]),
            F=np.array(ev.log_F[start:]),
            metric_columns=columns,
            metrics=np.array(ev.log_metrics[start:]).reshape(stop - start, len(columns)),
        )
        name = f"evaluations-{start:07d}.npz"
        self._chunks.append([name, start, stop])
        return {self.ckpt / name: buf.getvalue()}

    def _algorithm_bytes(self) -> bytes:
        """The pymoo algorithm pickled without its initial sampling, the DOE population.

        pymoo reads the sampling only to build the first generation, yet it is most of the
        pickle (320 evaluated individuals of a default run's ~420 kB, ~8 of its ~11 ms at
        every generation). It is the DOE's designs, which doe_state.json holds, so
        :meth:`load_checkpoint` rebuilds it from there. A shallow copy leaves the live
        algorithm untouched (a Ctrl-C during the pickle cannot strip it).
        """
        algorithm = self.algorithm
        assert algorithm is not None
        stripped = copy.copy(algorithm)
        stripped.initialization = copy.copy(algorithm.initialization)
        stripped.initialization.sampling = None
        return pickle.dumps(stripped)

    def _doe_sampling(self) -> Population:
        """The DOE's designs as the NSGA-II initial population (unevaluated: pymoo sends
        them through the evaluator, which answers them from the log)."""
        assert self.doe_state is not None
        return Population.new("X", np.asarray(self.doe_state.X, dtype=float))

    def save_checkpoint(self) -> None:
        t0 = time.perf_counter()
        chunks = len(self._chunks)
        files = self._evaluation_files()
        doe = self._doe_json() if self.doe_state is not None else None
        # unchanged all through NSGA-II: the file already holds these bytes, and writing and
        # syncing its ~270 kB again at every generation bought nothing
        if doe is not None and doe != self._doe_on_disk:
            files[self.ckpt / "doe_state.json"] = doe
        if self.algorithm is not None:
            files[self.ckpt / "algorithm.pkl"] = self._algorithm_bytes()
        files[self.ckpt / "state.json"] = _json_bytes(
            {
                "stage": self.stage,
                "history": self.history,
                "timings": self.timings,
                "stop_reason": self.stop_reason,
                "evaluation_files": self._chunks,
            }
        )
        # all files or none: a full disk must not leave a checkpoint of two moments
        self.interrupts.writing = True
        try:
            atomic_write_files(files)
        except BaseException:
            del self._chunks[chunks:]  # not written: the next save writes these rows again
            raise
        finally:
            self.interrupts.writing = False
        self._doe_on_disk = doe
        self._checkpointed = self._state_in_words()
        self.timings["io_s"] += time.perf_counter() - t0

    def _stop_if_asked(self) -> None:
        """The safe point: right after a checkpoint, honour a pending Ctrl-C."""
        if self.interrupts.requested:
            raise RunInterrupted(
                f"interrupted after {self.where()}; the last checkpoint ({self.ckpt}) is safe"
            )

    def _report(self, stage: str, step: str, detail: str, F: np.ndarray) -> None:
        self.progress.update(
            Status(
                stage=stage,
                step=step,
                evaluations=self.evaluator.n_evaluated,
                best_f1=float(F[:, 0].min()),
                best_f2=float(F[:, 1].min()),
                elapsed_s=time.perf_counter() - self._session_start,
                left_s=self._time_left(),
                detail=detail,
            )
        )

    def _time_left(self) -> float | None:
        """An estimate of the seconds left, to the generation cap (the stopping rules may end
        the run sooner; it is extrapolated from the rates so far, not a bound).

        The DOE's remaining designs are charged the DOE's own time per design (which
        includes fitting the Kriging models); the generations left, the time per
        generation so far or, before the first, the simulation time per design. The
        session's first call is left out of the rates: it may carry the simulator's
        one-off compile (~30 s), which made the first estimate of a default run an hour
        instead of two minutes. So there is no estimate until a second call is timed.
        """
        d, g, t = self.settings.doe, self.settings.nsga2, self.settings.termination
        calls = self.evaluator.dispatch[1:]
        designs = sum(c["designs"] for c in calls)
        if not designs:
            return None
        per_design = sum(c["wall_s"] for c in calls) / designs
        compile_s = max(
            self.evaluator.dispatch[0]["wall_s"]
            - per_design * self.evaluator.dispatch[0]["designs"],
            0.0,
        )
        left, doe_left = 0.0, 0
        if self.stage == "doe":
            doe_done = len(self.doe_state.X) if self.doe_state is not None else 0
            doe_left = max(d.budget - doe_done, 0)
            left += doe_left * max(self.timings["doe_s"] - compile_s, 0.0) / max(doe_done, 1)
        if self.generation:
            per_generation = self.timings["nsga2_s"] / self.generation
        else:
            per_generation = g.n_offsprings * per_design
        room = max(t.max_evaluations - self.evaluator.n_evaluated - doe_left, 0)
        generations = min(t.max_generations - self.generation, room // g.n_offsprings)
        return left + max(generations, 0) * per_generation

    def load_checkpoint(self) -> None:
        state = _read_checkpoint_file(self.ckpt / "state.json", lambda p: json.loads(p.read_text()))
        try:
            self.stage = state["stage"]
            self.history = state["history"]
            self.timings = state["timings"]
            self.stop_reason = state["stop_reason"]
        except (KeyError, TypeError) as exc:
            raise _damaged(self.ckpt / "state.json", f"no entry {exc}") from None
        # checkpoints written before the per-save files hold every row in one file
        self._chunks = state.get("evaluation_files", [["evaluations.npz", 0, None]])
        for name, start, _ in self._chunks:
            data = _read_checkpoint_file(self.ckpt / name, _evaluation_chunk)
            if start != len(self.evaluator.log_X):
                raise UserError(
                    f"{self.ckpt / name} starts at row {start} but {len(self.evaluator.log_X)} "
                    "rows came before it; expected the checkpoint's files to follow each other"
                )
            self.evaluator.preload(*data)
        self._chunks = [
            [name, start, len(self.evaluator.log_X) if stop is None else stop]
            for name, start, stop in self._chunks
        ]
        if (self.ckpt / "doe_state.json").exists():
            self.doe_state = _read_checkpoint_file(
                self.ckpt / "doe_state.json",
                lambda p: DOEState.from_dict(json.loads(p.read_text())),
            )
        if (self.ckpt / "algorithm.pkl").exists():
            self.algorithm = _read_checkpoint_file(
                self.ckpt / "algorithm.pkl", lambda p: pickle.loads(p.read_bytes())
            )
            self.algorithm.problem = self.problem
            # checkpoints before the sampling was left out hold it; leave theirs as it was
            if self.algorithm.initialization.sampling is None and self.doe_state is not None:
                self.algorithm.initialization.sampling = self._doe_sampling()
        self._checkpointed = self._state_in_words()

    # ---------------------------------------------------------------- stages
    def run_doe_stage(self) -> None:
        d = self.settings.doe
        space = self.study.space
        # DOE time excludes checkpoint writes, which save_checkpoint books as I/O
        started = time.perf_counter()

        def on_batch(state: DOEState) -> None:
            nonlocal started
            self.doe_state = state
            q2 = state.q2_history[-1]["q2"] if state.q2_history else []
            batch = len(state.q2_history) - 1
            self.timings["doe_s"] += time.perf_counter() - started
            self.save_checkpoint()
            self._report(
                "DOE",
                f"batch {batch} ({len(state.X)} of at most {d.budget} designs)",
                f"DOE batch {batch}: {len(state.X)} designs, "
                f"Q2 = {', '.join(f'{v:.3f}' for v in q2)}, "
                f"best f1 {state.F[:, 0].min():.4f}",
                state.F,
            )
            self._stop_if_asked()
            started = time.perf_counter()

        self.doe_state = run_doe(
            lambda X: self.evaluator.evaluate(X)[0],
            space.lower,
            space.upper,
            n_initial=d.n_initial,
            batch_size=d.batch_size,
            budget=d.budget,
            q2_target=d.q2_target,
            min_distance=d.min_distance,
            seed=self.settings.seed,
            state=self.doe_state,
            on_batch=on_batch,
        )
        self.timings["doe_s"] += time.perf_counter() - started
        self.stage = "nsga2"
        self.save_checkpoint()
        self._stop_if_asked()

    def _new_algorithm(self) -> NSGA2:
        g = self.settings.nsga2
        n_var = self.study.space.n_var
        algorithm = NSGA2(
            pop_size=g.pop_size,
            n_offsprings=g.n_offsprings,
            sampling=self._doe_sampling(),
            crossover=SBX(prob=g.crossover_prob, eta=g.crossover_eta),
            mutation=PM(prob=1.0, prob_var=g.mutation_prob or 1.0 / n_var, eta=g.mutation_eta),
            eliminate_duplicates=g.eliminate_duplicates,
        )
        algorithm.setup(self.problem, seed=self.settings.seed, verbose=False)
        return algorithm

    def _objectives_and_front(self) -> tuple[np.ndarray, np.ndarray]:
        """Every evaluation's (f1, f2) and the indices of their Pareto front.

        Both grow from the last call's (see :func:`extend_front`): converting the whole
        log and sorting it at every generation cost 2 s of a default run.
        """
        log = self.evaluator.log_F
        start = len(self._F)
        if len(log) > start:
            self._F = np.concatenate([self._F, np.array(log[start:]).reshape(-1, 2)])
        self._front = extend_front(self._front, self._F, start, self.settings.objectives.penalty)
        return self._F, self._front

    def _record_generation(self, gen: int, elapsed: float) -> None:
        F, index = self._objectives_and_front()
        front = F[index]
        hv = hypervolume(front, self.settings.termination.hv_reference)
        self.history.append(
            {
                "generation": gen,
                "evaluations": self.evaluator.n_evaluated,
                "best_f1": float(F[:, 0].min()),
                "best_f2": float(F[:, 1].min()),
                "hypervolume": hv,
                "front_size": int(len(front)),
                "elapsed_s": round(elapsed, 3),
            }
        )

    def _should_stop(self) -> str:
        t = self.settings.termination
        gen = self.history[-1]["generation"]
        if gen >= t.max_generations:
            return f"max_generations ({t.max_generations})"
        if self.evaluator.n_evaluated + self.settings.nsga2.n_offsprings > t.max_evaluations:
            return f"max_evaluations ({t.max_evaluations})"
        if len(self.history) > t.window:
            old = self.history[-1 - t.window]["hypervolume"]
            new = self.history[-1]["hypervolume"]
            if new - old <= t.hv_tolerance * max(abs(old), 1e-12):
                return (
                    f"hypervolume grew < {t.hv_tolerance:g} (relative) over {t.window} generations"
                )
        return ""

    def run_nsga2_stage(self) -> None:
        if self.algorithm is None:
            self.algorithm = self._new_algorithm()
            gen = 0
        else:
            gen = self.history[-1]["generation"] if self.history else 0
        algorithm = self.algorithm
        t_max = self.settings.termination.max_generations
        while not self.stop_reason:
            t0 = time.perf_counter()
            pop = algorithm.ask()
            algorithm.evaluator.eval(self.problem, pop)
            algorithm.tell(infills=pop)
            gen += 1
            elapsed = time.perf_counter() - t0
            self.timings["nsga2_s"] += elapsed
            self._record_generation(gen, elapsed)
            self.stop_reason = self._should_stop()
            if self.stop_reason:
                self.stage = "done"
            self.save_checkpoint()
            h = self.history[-1]
            per_gen = self.timings["nsga2_s"] / max(gen, 1)
            self._report(
                "NSGA-II",
                f"generation {gen} of at most {t_max}",
                f"gen {gen:3d} | evals {h['evaluations']:6d} | best f1 {h['best_f1']:.4f} | "
                f"best f2 {h['best_f2']:.4f} | HV {h['hypervolume']:.4f} | "
                f"<= {per_gen * max(t_max - gen, 0):5.0f} s left",
                self._F,
            )
            if not self.stop_reason:
                self._stop_if_asked()


def _open_resumed(
    run_dir: Path,
    segment: str,
    config: dict[str, Any],
    make_run: Callable[[Path], Run],
    force: bool = False,
) -> Run:
    if not (run_dir / CONFIG).is_file():
        raise FileNotFoundError(f"{run_dir} is not a pedopt run directory (no config.toml)")
    stored = absolute_paths(load_toml(run_dir / CONFIG))
    if stored.get("segment") != segment:
        raise UserError(
            f"{run_dir} is a {stored.get('segment')!r} run; cannot resume it as "
            f"a {segment!r} optimisation"
        )
    refusal = resume_refusal(run_dir, stored)
    if refusal is not None:
        raise UserError(refusal)
    changes = config_differences(stored, json.loads(json.dumps(config)))
    if changes:
        raise UserError(
            f"refusing to resume {run_dir}: the configuration changed: " + "; ".join(changes[:8])
        )
    check_writable(run_dir, option="--resume", folder=True)
    missing = _missing_checkpoint(run_dir)
    if missing is not None and not force:
        raise UserError(
            f"cannot resume {run_dir}: {missing}, so its progress is lost; to start it again "
            f"in place add --force, or start a new run with --out"
        )
    run = make_run(run_dir)
    if missing is not None:  # --force: start again in place, from an empty checkpoint
        shutil.rmtree(run_dir / CHECKPOINT, ignore_errors=True)
        (run_dir / CHECKPOINT).mkdir()
    elif (run_dir / CHECKPOINT / "state.json").exists():
        run.load_checkpoint()
    return run


def _evaluation_chunk(path: Path) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    with np.load(path, allow_pickle=False) as data:
        columns = [str(c) for c in data["metric_columns"]]
        return data["X"], data["F"], pd.DataFrame(data["metrics"], columns=columns)


def _damaged(path: Path, what: str) -> UserError:
    return UserError(
        f"{path}: the checkpoint file is damaged or missing ({what}); the run cannot resume "
        f"from it: restore the file, or start again in place with --resume {path.parent.parent} "
        "--force (its results so far are lost), or in a new folder with --out"
    )


def _read_checkpoint_file(path: Path, read: Callable[[Path], Any]) -> Any:
    """``read(path)``, with a damaged or missing file as one line naming it and what to do."""
    try:
        return read(path)
    except FileNotFoundError:
        raise _damaged(path, "the file is missing") from None
    except (
        OSError,
        EOFError,
        ValueError,  # JSONDecodeError, a torn npz
        KeyError,
        TypeError,
        pickle.UnpicklingError,
        zipfile.BadZipFile,
        AttributeError,  # a pickle of classes this version does not have
    ) as exc:
        raise _damaged(
            path, f"{exc.__class__.__name__}: {' '.join(str(exc).split())[:120]}"
        ) from None


def _missing_checkpoint(run_dir: Path) -> str | None:
    """Why ``run_dir`` has made progress whose checkpoint is gone, or None if it made none.

    A run directory gets its ``checkpoint/`` folder when it is created, so a run killed
    before its first save has an empty one; a folder that is gone, or that holds files
    but no ``state.json``, was deleted or damaged after the run had made progress.
    """
    ckpt = run_dir / CHECKPOINT
    if (ckpt / "state.json").exists():
        return None
    if not ckpt.is_dir():
        return f"its checkpoint folder {ckpt} is missing"
    if any(ckpt.iterdir()):
        return f"{ckpt / 'state.json'} is missing"
    outputs = [n for n in (MANIFEST, "evaluations.csv", "pareto.csv") if (run_dir / n).exists()]
    if outputs:
        return f"it has outputs ({', '.join(outputs)}) but an empty checkpoint folder"
    return None


def _create(run_dir: Path, config: dict[str, Any]) -> None:
    """The run directory and its ``config.toml``; nothing is left behind if that fails."""
    created = not run_dir.exists()
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / CHECKPOINT).mkdir(exist_ok=True)  # its absence later means it was deleted
        atomic_write_text(run_dir / CONFIG, tomli_w.dumps(config))
    except BaseException:
        if created and run_dir.is_dir():
            shutil.rmtree(run_dir, ignore_errors=True)
        raise


def start_run(
    study_name: str | Path,
    settings: OptimiseSettings,
    *,
    out_dir: str | Path | None = None,
    corridor_dir: str | Path | None = None,
    resume: str | Path | None = None,
    jobs: int = 1,
    scheduler: str | None = None,
    connect_timeout: float = CONNECT_TIMEOUT_S,
    progress: Progress | None = None,
    force: bool = False,
) -> Run:
    """Validate every input and start the backend; only then create (or reopen) the run.

    Nothing is written before the settings, corridors, model, output folder and
    evaluation backend are all known to be good, so a failed start leaves no run
    directory behind and the same command can simply be run again. A resumed run
    whose outputs are all written is returned with :attr:`Run.finished` set and no
    backend started.

    ``study_name`` is a shipped segment (``leg``, ``thigh``: its study in
    ``configs/studies/``) or a study file. ``scheduler`` (``local:N`` or
    ``tcp://HOST:PORT``, given up on after ``connect_timeout`` seconds) evaluates on Dask
    instead of ``jobs`` local processes; it is not part of the run's configuration
    (results do not depend on it), so a run may be resumed on another backend.
    ``force`` lets a resumed run whose checkpoint was deleted start again in place.
    """
    check_backend(jobs, scheduler, connect_timeout)
    study = load_study(
        study_name, corridor_dir=corridor_dir, travel_margin_m=settings.travel_margin_mm * 1e-3
    )
    segment = study.segment
    # the study's own f2 target (or f2 off) replaces the profile's; config.toml records it
    objectives = study.objective_settings(settings.objectives)
    if objectives != settings.objectives:
        settings = replace(settings, objectives=objectives)
    config = resolved_config(study, settings)

    def make_run(run_dir: Path) -> Run:
        return Run(
            study,
            settings,
            run_dir,
            jobs=jobs,
            scheduler=scheduler,
            connect_timeout=connect_timeout,
            progress=progress,
        )

    if resume is not None:
        run = _open_resumed(Path(resume), segment, config, make_run, force)
        if run.stage != "done":  # a finished search needs no workers to write outputs
            run.evaluator.start()
        return run
    if out_dir is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out_dir = repo_root() / "runs" / f"{segment}-{stamp}"
    run_dir = Path(out_dir)
    if run_dir.is_dir() and any(run_dir.iterdir()):
        raise FileExistsError(
            f"{run_dir} exists and is not empty; use --resume {run_dir} or another --out"
        )
    check_writable(run_dir, option="--out", folder=True)
    run = make_run(run_dir)
    try:
        run.evaluator.start()  # an unreachable cluster fails here, before any file
        _create(run_dir, config)
    except BaseException:
        run.evaluator.close()
        raise
    return run


def execute(run: Run) -> RunResult:
    """Run (or finish) the stages, then write every output.

    Ctrl-C stops the run at the next checkpoint (or at once, on a second Ctrl-C)
    with :class:`~pedopt.errors.RunInterrupted`; the checkpoint is then whole, and
    ``start_run(..., resume=run.dir)`` carries on from it.
    """
    t_start = time.perf_counter()
    run._session_start = t_start
    with run.interrupts.installed():
        try:
            if run.stage == "doe":
                run.run_doe_stage()
            if run.stage == "nsga2":
                run.run_nsga2_stage()
            run.progress.note(
                f"search done ({run.stop_reason}); re-simulating and rating the front "
                "(ISO/TS 18571), then writing the tables and plots"
            )
            result = write_outputs(run)
            _write_manifest(run, t_start)
            if run.interrupts.requested:  # noted while the outputs were written: they are whole
                raise RunInterrupted(f"interrupted after the final outputs of {run.dir}")
        except KeyboardInterrupt:
            raise RunInterrupted(
                f"interrupted after {run.where()}; the last checkpoint ({run.ckpt}) is safe"
            ) from None
        except Exception as exc:
            # a terminal's Ctrl-C also reaches worker processes, whose failure then
            # surfaces here; the checkpoint before it is intact
            if run.interrupts.requested and not isinstance(exc, RunInterrupted | OSError):
                raise RunInterrupted(
                    f"interrupted after {run.where()}; the last checkpoint ({run.ckpt}) is safe"
                ) from exc
            raise
        finally:
            run.progress.close()
            run.evaluator.close()  # stop worker pools or a local Dask cluster
    return result


def _write_manifest(run: Run, t_start: float) -> None:
    manifest = {
        "pedopt": __version__,
        "versions": _versions(),
        "platform": platform.platform(),
        "git_revision": _git_revision(),
        "segment": run.study.segment,
        "profile": run.settings.profile,
        "seed": run.settings.seed,
        "jobs": run.evaluator.jobs,
        "parallel": run.evaluator.parallel_summary(),
        "evaluations": run.evaluator.n_evaluated,
        "doe_evaluations": len(run.doe_state.X) if run.doe_state is not None else 0,
        "generations": run.history[-1]["generation"] if run.history else 0,
        "stop_reason": run.stop_reason,
        "doe_stop_reason": run.doe_state.stop_reason if run.doe_state is not None else None,
        "timings_s": run.timings | {"this_session_s": time.perf_counter() - t_start},
        "corridor_provenance": {n: c.provenance for n, c in run.study.corridors.items()},
        # which bottoming-out point the skin used, and why (empty without skin)
        "study_notes": run.study.notes,
        "f2": run.study.ratio_text(run.settings.objectives),
    }
    atomic_write_json(run.dir / MANIFEST, manifest)


__all__ = ["METRICS", "Progress", "Run", "RunResult", "execute", "start_run"]
