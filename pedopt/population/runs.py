"""Calibrate every member of a population, one calibration per task of the parallel layer.

A member is a specimen (its study from :func:`pedopt.population.inputs.plan_inputs`) or the
corridor fit (the study itself against the population corridor). Each task starts, resumes or
keeps the member's ordinary run directory, then computes its injury moments, so a killed
population run resumes member by member and a finished member is never run again. A member
that fails is recorded as failed with its reason; the others go on.

With several workers each task uses one numba thread: the tasks already fill the cores.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pedopt.errors import RunInterrupted, UserError
from pedopt.optimise.progress import Progress
from pedopt.optimise.settings import OptimiseSettings
from pedopt.parallel import open_backend
from pedopt.rundir import is_finished, is_run_dir

DONE, FAILED, PENDING = "done", "failed", "pending"


@dataclass(frozen=True)
class Task:
    """One member's calibration, as a worker receives it (everything picklable)."""

    id: str
    study: str
    corridor_dir: str
    run_dir: str
    settings: OptimiseSettings
    progress_interval_s: float
    single_thread: bool


def label(member_id: str) -> str:
    """How progress lines and messages name a member."""
    return "corridor fit" if member_id == "corridor" else f"specimen {member_id}"


def calibrate_member(task: Task) -> dict[str, Any]:
    """Start, resume or keep one member's run, then its injury moments (runs in a worker)."""
    from pedopt.injury import INJURY_CSV, injury_moments
    from pedopt.optimise.driver import execute, start_run

    if task.single_thread:
        try:
            import numba

            numba.set_num_threads(1)
        except ImportError:  # pragma: no cover
            pass
    run_dir = Path(task.run_dir)
    t0 = time.perf_counter()
    out: dict[str, Any] = {"id": task.id, "status": DONE, "reason": "", "kept": False}
    try:
        if is_finished(run_dir):
            out["kept"] = True
        else:
            run = start_run(
                task.study,
                task.settings,
                out_dir=None if is_run_dir(run_dir) else run_dir,
                resume=run_dir if is_run_dir(run_dir) else None,
                corridor_dir=task.corridor_dir,
                progress=Progress(
                    "never" if task.progress_interval_s < 0 else "always",
                    max(task.progress_interval_s, 0.0),
                    label=label(task.id),
                ),
            )
            if not run.finished:
                execute(run)
            if run.interrupts.requested:
                raise KeyboardInterrupt
        if not (out["kept"] and (run_dir / INJURY_CSV).is_file()):
            injury_moments(run_dir, "selected", corridor_dir=task.corridor_dir)
    except (KeyboardInterrupt, RunInterrupted):
        raise
    except UserError as exc:
        out.update(status=FAILED, reason=str(exc))
    except Exception as exc:  # noqa: BLE001 - one member's crash must not stop the others
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        out.update(status=FAILED, reason=f"internal error: {last}")
    out["seconds"] = time.perf_counter() - t0
    return out


def calibrate_all(
    tasks: list[Task], *, jobs: int = 1, scheduler: str | None = None
) -> list[dict[str, Any]]:
    """Every task through the backend of ``--jobs``/``--scheduler``; results in task order."""
    backend = open_backend(jobs, scheduler)
    try:
        return backend.map(calibrate_member, [(t,) for t in tasks])
    finally:
        backend.close()


def make_tasks(
    members: list[tuple[str, Path, Path, Path]],
    settings: OptimiseSettings,
    *,
    single_thread: bool,
    progress_interval_s: float,
) -> list[Task]:
    """Tasks for (id, study file, corridor folder, run folder) of each member.

    ``single_thread``: the tasks run in worker processes side by side, each with one numba
    thread (the workers already fill the cores)."""
    return [
        Task(
            id=mid,
            study=os.fspath(study),
            corridor_dir=os.fspath(corridors),
            run_dir=os.fspath(run_dir),
            settings=settings,
            progress_interval_s=progress_interval_s,
            single_thread=single_thread,
        )
        for mid, study, corridors, run_dir in members
    ]


def say(text: str) -> None:
    """One progress line of the population run itself."""
    print(f"pedopt: {text}", file=sys.stderr, flush=True)


__all__ = [
    "DONE",
    "FAILED",
    "PENDING",
    "Task",
    "calibrate_all",
    "calibrate_member",
    "label",
    "make_tasks",
    "say",
]
