"""The extra calibrations of an analysis: other seeds, and fits to corridors drawn from the band.

Each calibration is an ordinary run directory made by the driver (``start_run`` +
``execute``), so it is checkpointed per generation and a killed analysis resumes it where it
stopped. They run one after another, each spreading its evaluations over the backend of
``--jobs``/``--scheduler``: a calibration's generations are sequential, so running several
side by side would only pay off with more workers than one generation's designs keep busy,
and on this 2-core machine one calibration already fills both cores with numba threads.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pedopt.config import load_toml
from pedopt.corridors import Corridor, synthetic_corridor, write_corridor
from pedopt.errors import UserError
from pedopt.optimise.driver import execute, start_run
from pedopt.optimise.progress import Status, plain_line
from pedopt.optimise.settings import OptimiseSettings
from pedopt.rundir import (
    CONFIG,
    RunData,
    absolute_paths,
    config_differences,
    is_finished,
    is_run_dir,
    resolved_config,
)
from pedopt.study import Study, load_study

# A calibration of another seed may differ from the analysed run only here (the model file's
# path may differ between checkouts: its digest is compared); a corridor-scatter fit also in
# its corridors.
_SEED_KEYS = {"settings.seed", "model_config"}
_CORRIDOR_KEYS = ("corridor_dir", "corridor_digest", "corridors.")


class Prefixed:
    """A calibration's progress (the driver's ``update``/``close``) as the analysis's lines.

    Each driver status becomes one message of ``progress`` with ``prefix`` before it,
    so the analysis's own rate limit applies to the calibrations it runs.
    """

    def __init__(self, progress: Callable[[str], None], prefix: str) -> None:
        self.progress = progress
        self.prefix = prefix

    def __call__(self, message: str) -> None:
        self.progress(f"{self.prefix}{message}")

    def update(self, status: Status) -> None:
        self(plain_line(status).removeprefix("pedopt: "))

    def note(self, text: str) -> None:
        self(text)

    def close(self) -> None:
        """Nothing to end: the analysis writes whole lines."""


def _differences(main: dict[str, Any], other: dict[str, Any], corridors: bool) -> list[str]:
    out = []
    for line in config_differences(main, json.loads(json.dumps(other))):
        key = line.split(":", 1)[0]
        if key in _SEED_KEYS or (corridors and key.startswith(_CORRIDOR_KEYS)):
            continue
        out.append(line)
    return out


def check_reusable(run: RunData, path: str | Path) -> int:
    """The seed of finished run ``path``, a calibration of ``run``'s problem with another seed."""
    path = Path(path)
    if not is_run_dir(path) or not is_finished(path):
        raise UserError(
            f"--reuse {path}: not a finished pedopt run (needs config.toml, manifest.json and "
            "pareto.csv); expected the output folder of a completed `pedopt optimise`"
        )
    other = absolute_paths(load_toml(path / CONFIG))
    changes = _differences(run.config, other, corridors=False)
    if changes:
        raise UserError(
            f"--reuse {path}: it calibrates another problem than {run.dir} (beyond the seed): "
            + "; ".join(changes[:6])
        )
    return int(other["settings"]["seed"])


def seed_list(main_seed: int, reused: list[int], k: int) -> list[int]:
    """``k`` distinct seeds: the run's, the reused runs', then main_seed + 1, + 2, ..."""
    seeds = [main_seed]
    for s in reused:
        if s in seeds:
            raise UserError(
                f"two calibrations with seed {s} (the run and --reuse, or two --reuse runs); "
                "expected runs of distinct seeds"
            )
        seeds.append(s)
    step = 1
    while len(seeds) < k:
        if main_seed + step not in seeds:
            seeds.append(main_seed + step)
        step += 1
    return seeds


def calibrate(
    run: RunData,
    settings: OptimiseSettings,
    run_dir: Path,
    *,
    corridor_dir: str | Path,
    corridors_changed: bool,
    jobs: int,
    scheduler: str | None,
    progress: Prefixed,
) -> Path:
    """Make, resume or keep the calibration in ``run_dir``; return its directory.

    Refused when the driver would calibrate another problem than ``run``'s (other model
    file, other optimiser settings apart from the seed, other corridors unless
    ``corridors_changed``).
    """
    if is_finished(run_dir):
        return run_dir
    # the run's own study file (a shipped segment's, or e.g. the skin-damping variant's)
    target = run.study.source_path
    study = load_study(
        target, corridor_dir=corridor_dir, travel_margin_m=settings.travel_margin_mm * 1e-3
    )
    changes = _differences(
        run.config, resolved_config(study, settings), corridors=corridors_changed
    )
    if changes:
        raise UserError(
            f"cannot calibrate {run.dir}'s problem again with the driver: "
            + "; ".join(changes[:6])
            + "; expected the study, model and settings the run used"
        )
    resume = run_dir if is_run_dir(run_dir) else None
    new = start_run(
        target,
        settings,
        out_dir=run_dir,
        corridor_dir=corridor_dir,
        resume=resume,
        jobs=jobs,
        scheduler=scheduler,
        progress=progress,  # type: ignore[arg-type]  # Prefixed has the update and close it uses
    )
    execute(new)
    if new.interrupts.requested:
        # Ctrl-C after the calibration's last checkpoint: the driver finished it (complete,
        # kept on resume); the analysis stops here rather than drop the request
        raise KeyboardInterrupt
    return new.dir


# --------------------------------------------------------------------------- corridor scatter


def band_fraction(corridor: Corridor) -> float:
    """Median relative half-width of the band: the drawn corridors' band (only for 'inside')."""
    mean = np.abs(corridor.mean)
    ok = mean > 1e-9 * max(float(mean.max()), 1e-300)
    half = (corridor.upper - corridor.lower)[ok] / 2 / mean[ok]
    return float(np.median(half)) if half.size else 0.0


def correlated_factor(x: np.ndarray, length: float) -> np.ndarray:
    """F with F @ F.T the squared-exponential correlation of the normalised abscissa x."""
    t = (x - x[0]) / max(float(x[-1] - x[0]), 1e-300)
    cov = np.exp(-0.5 * ((t[:, None] - t[None, :]) / length) ** 2)
    # the squared-exponential covariance is numerically singular on a dense grid: an
    # eigen-decomposition with the negative round-off clipped, not a Cholesky factor
    w, v = np.linalg.eigh(cov)
    return v * np.sqrt(np.clip(w, 0.0, None))


def scatter_draws(
    study: Study, mode: str, samples: int, correlation: float, seed: int
) -> dict[str, dict[str, np.ndarray]]:
    """Draw name -> configuration -> average curve of a corridor drawn from the band.

    The band is read as average +- 1 SD (:data:`pedopt.uncertainty.settings.
    CORRIDOR_SCATTER_SOURCE`): 'edges' gives 'upper' and 'lower'; 'sampled' gives
    ``samples`` curves ``average + z(x) * half-width``; 'none' nothing.
    """
    if mode == "none":
        return {}
    if mode == "edges":
        return {
            "upper": {n: np.array(c.upper) for n, c in study.corridors.items()},
            "lower": {n: np.array(c.lower) for n, c in study.corridors.items()},
        }
    factors = {
        name: correlated_factor(np.asarray(c.x, dtype=float), correlation)
        for name, c in study.corridors.items()
    }
    draws: dict[str, dict[str, np.ndarray]] = {}
    for i in range(samples):
        curves = {}
        for j, (name, c) in enumerate(study.corridors.items()):
            rng = np.random.default_rng([seed, i, j])
            z = factors[name] @ rng.standard_normal(len(c.x))
            curves[name] = c.mean + z * (c.upper - c.lower) / 2
        draws[f"sample-{i + 1}"] = curves
    return draws


def write_scatter_corridors(study: Study, curves: dict[str, np.ndarray], folder: Path) -> Path:
    """Write one draw's corridors (``synthetic``, sidecars copied from the run's) to ``folder``."""
    for name, values in curves.items():
        template = study.corridors[name]
        corridor = synthetic_corridor(
            name, template.x, values, band_fraction=band_fraction(template), template=template
        )
        write_corridor(corridor, folder)
    return folder


def with_seed(settings: OptimiseSettings, seed: int) -> OptimiseSettings:
    """``settings`` with another seed (everything else kept, as the driver resolves it)."""
    return dataclasses.replace(settings, seed=seed)


__all__ = [
    "Prefixed",
    "band_fraction",
    "calibrate",
    "check_reusable",
    "scatter_draws",
    "seed_list",
    "with_seed",
    "write_scatter_corridors",
]
