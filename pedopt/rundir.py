"""The run-directory format: file names, the resolved ``config.toml``, and reading a run back.

The driver writes a run through these names and functions; injury, export,
report and uncertainty read it through :func:`open_run`. A run directory is
tied to the corridors and model it calibrated against by their digests, so a
changed corridor or model is refused instead of silently simulated.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pedopt.config import load_toml
from pedopt.errors import UserError
from pedopt.numerics import NUMERICS_VERSION, resimulation_note, run_numerics
from pedopt.run_settings import OptimiseSettings, settings_from_dict
from pedopt.study import Study, load_study

CONFIG = "config.toml"
MANIFEST = "manifest.json"
EVALUATIONS = "evaluations.csv"
DOE = "doe.csv"
DOE_Q2 = "doe_q2.csv"
HISTORY = "history.csv"
PARETO = "pareto.csv"
COLUMNS_FILE = "columns.csv"
"""Unit and meaning of every column of evaluations.csv and pareto.csv."""
SELECTED = "selected.json"
INJURY = "injury.csv"
REPORT = "report.html"
CHECKPOINT = "checkpoint"
FIGURES = ("pareto.png", "fits.png", "convergence.png")


def corridor_digest(study: Study) -> str:
    """Hash of the corridor data the run calibrates against."""
    h = hashlib.sha256()
    for name, c in sorted(study.corridors.items()):
        h.update(name.encode())
        for arr in (c.deflection_mm, c.mean_Nm, c.lower_Nm, c.upper_Nm):
            h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
        h.update(repr((c.bottoming_out_mm, c.ram_speed_m_s, c.risk50_moment_Nm)).encode())
    return h.hexdigest()[:16]


def content_digest(model: Any) -> str:
    """Hash of a model's resolved content (a variant and the file it extends, together)."""
    text = json.dumps(model.raw, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def model_digest(path: Path, extra: str = "") -> str:
    """Hash of a rig or study file's content (its comments do not count), and ``extra``."""
    text = json.dumps(load_toml(path), sort_keys=True, default=str) + extra
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def rig_digest(spec: Any) -> str:
    """Hash of a rig: its file's content and the motion table it resolves to (a table may
    live in a CSV the rig file names, which the file's own digest would not see)."""
    table = "" if spec.motion_table is None else json.dumps(spec.motion_table)
    return model_digest(spec.source_path, table)


def resolved_config(study: Study, settings: OptimiseSettings) -> dict[str, Any]:
    """The complete run configuration written to ``config.toml`` and compared on resume."""
    return {
        "segment": study.segment,
        "numerics": NUMERICS_VERSION,
        "study": str(study.source_path),
        "study_digest": model_digest(study.source_path),
        "rig_digests": {n: rig_digest(r.spec) for n, r in study.rigs.items()},
        "corridor_dir": str(study.corridor_dir),
        "corridor_digest": corridor_digest(study),
        "corridors": {n: c.provenance for n, c in study.corridors.items()},
        "model_config": str(study.model.source_path),
        "model_digest": content_digest(study.model),
        "variables": study.space.names,
        "settings": settings.to_dict(),
    }


PATH_KEYS = ("study", "corridor_dir", "model_config")
"""The paths in ``config.toml``; recorded absolute, but relative in runs made before."""


def absolute_paths(config: dict[str, Any]) -> dict[str, Any]:
    """``config`` with its relative paths made absolute, relative to where pedopt runs
    (as they were read when recorded relative)."""
    out = dict(config)
    for key in PATH_KEYS:
        if isinstance(out.get(key), str):
            out[key] = str(Path(out[key]).absolute())
    return out


def config_differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Human-readable differences between two nested configurations (``key: old -> new``)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            key = f"{prefix}.{k}" if prefix else str(k)
            if k not in a or k not in b:
                out.append(
                    f"{key}: {'missing' if k not in a else a[k]!r} -> "
                    f"{'missing' if k not in b else b[k]!r}"
                )
            else:
                out += config_differences(a[k], b[k], key)
        return out
    return [] if a == b else [f"{prefix}: {a!r} -> {b!r}"]


def is_run_dir(path: str | os.PathLike) -> bool:
    """True when ``path`` holds a run's ``config.toml``."""
    return (Path(path) / CONFIG).is_file()


def is_finished(path: str | os.PathLike) -> bool:
    """True when the run wrote its final outputs (``manifest.json`` and ``pareto.csv``)."""
    path = Path(path)
    return (path / MANIFEST).is_file() and (path / PARETO).is_file()


@dataclass
class RunData:
    """A finished calibration run read back from its directory."""

    dir: Path
    config: dict[str, Any]
    settings: OptimiseSettings
    study: Study
    manifest: dict[str, Any] = field(default_factory=dict)
    selected: dict[str, Any] | None = None
    _noted: bool = field(default=False, repr=False, compare=False)

    @property
    def numerics(self) -> int:
        """The numerics version the run was made with (:mod:`pedopt.numerics`)."""
        return run_numerics(self.config)

    @property
    def segment(self) -> str:
        return self.study.segment

    def table(self, name: str) -> pd.DataFrame:
        """``pareto.csv`` / ``evaluations.csv`` etc. of the run (clear error if absent)."""
        path = self.dir / name
        if not path.is_file():
            raise FileNotFoundError(f"{path}: missing; expected a finished run (pedopt optimise)")
        return pd.read_csv(path)

    def sim_options(self, name: str, **changes: Any) -> Any:
        """The run's simulation options for one configuration (as the driver built them).

        Re-simulating a run made with other numerics says so, once (on stderr)."""
        note = resimulation_note(self.dir, self.config)
        if note is not None and not self._noted:
            self._noted = True
            print(f"pedopt: {note}", file=sys.stderr)
        return self.study.options_from_settings(name, self.settings, **changes)

    def require_selected(self) -> dict[str, Any]:
        if self.selected is None:
            raise UserError(
                f"{self.dir} has no selected design (selected.json missing); expected a "
                "finished run of `pedopt optimise`, or pass --design ID"
            )
        return self.selected

    def designs(self, design: str | int = "selected") -> tuple[pd.DataFrame, np.ndarray]:
        """Rows (with ``eval``) and the design matrix of 'selected', 'all' (Pareto) or an id."""
        design = parse_design(design)
        names = self.study.space.names
        if design == "selected":
            sel = self.require_selected()
            missing = [n for n in names if n not in sel.get("variables", {})]
            if missing:
                raise UserError(
                    f"{self.dir / SELECTED}: variables lack {', '.join(missing[:4])}; "
                    f"expected every {self.segment} variable"
                )
            rows = pd.DataFrame([{"eval": int(sel["eval"]), **sel["variables"]}])
        elif design == "all":
            rows = self.table(PARETO)
        else:
            evals = self.table(EVALUATIONS)
            rows = evals[evals["eval"] == design]
            if rows.empty:
                raise UserError(
                    f"design {design} is not an evaluation of {self.dir}; expected an eval id "
                    f"in {int(evals['eval'].min())}..{int(evals['eval'].max())} "
                    "(evaluations.csv), 'selected' or 'all'"
                )
        rows = rows.reset_index(drop=True)
        return rows, self.study.space.from_frame(rows)

    @property
    def selected_eval(self) -> int | None:
        return None if self.selected is None else int(self.selected["eval"])


def parse_design(design: str | int) -> str | int:
    """'selected', 'all' or a non-negative evaluation id; anything else is refused."""
    if isinstance(design, bool):
        raise UserError(f"design = {design!r}; expected 'selected', 'all' or an eval id")
    if isinstance(design, int | np.integer):
        if design < 0:
            raise UserError(f"design = {design}; expected an eval id >= 0")
        return int(design)
    text = str(design).strip()
    if text in ("selected", "all"):
        return text
    if text.isdigit():
        return int(text)
    raise UserError(
        f"design = {design!r}; expected 'selected', 'all' or an evaluation id (integer >= 0)"
    )


def open_run(
    run_dir: str | os.PathLike,
    *,
    corridor_dir: str | os.PathLike | None = None,
    segment: str | None = None,
    study_file: str | os.PathLike | None = None,
) -> RunData:
    """Read a run directory back: its config, settings, study, manifest and selection.

    The corridors and model are reloaded from the paths in ``config.toml`` (or
    ``corridor_dir``) and must hash to the digests recorded there: a design simulated
    against changed corridors or a changed model would not be the calibrated one.
    ``segment``, when given, must be the run's segment; ``study_file`` replaces the study
    file recorded in ``config.toml`` (a study folder that moved).
    """
    run_dir = Path(run_dir)
    if not is_run_dir(run_dir):
        raise FileNotFoundError(
            f"{run_dir} is not a pedopt run directory (no config.toml); expected the output "
            "folder of `pedopt optimise`"
        )
    config = absolute_paths(load_toml(run_dir / CONFIG))
    for key in ("segment", "settings", "corridor_digest", "model_digest", "corridor_dir"):
        if key not in config:
            raise UserError(f"{run_dir / CONFIG}: missing key {key}")
    run_segment = config["segment"]
    if segment is not None and segment != run_segment:
        raise UserError(f"{run_dir} is a {run_segment!r} run; expected a {segment!r} run")
    table = dict(config["settings"])
    profile = str(table.pop("profile", "run"))
    settings = settings_from_dict(table, profile, f"{run_dir / CONFIG}: [settings]")
    study = load_study(
        study_file if study_file is not None else config.get("study", run_segment),
        corridor_dir=corridor_dir if corridor_dir is not None else config["corridor_dir"],
        model_path=config.get("model_config"),
        travel_margin_m=settings.travel_margin_mm * 1e-3,
    )
    digest = corridor_digest(study)
    if digest != config["corridor_digest"]:
        raise UserError(
            f"the corridors in {study.corridor_dir} changed since run {run_dir} (digest "
            f"{digest} != {config['corridor_digest']} in config.toml); expected the corridors "
            "the run calibrated against (pass --corridors DIR)"
        )
    digest = content_digest(study.model)
    if digest != config["model_digest"]:
        raise UserError(
            f"the model config {study.model.source_path} changed since run {run_dir} (digest "
            f"{digest} != {config['model_digest']}); expected the model the run used"
        )
    for name, rig in study.rigs.items():
        recorded = config.get("rig_digests", {}).get(name)
        if recorded is not None and rig_digest(rig.spec) != recorded:
            raise UserError(
                f"the rig file {rig.spec.source_path} (or the motion table it names) changed "
                f"since run {run_dir}; expected the rig the run used"
            )
    manifest_path = run_dir / MANIFEST
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {}
    selected_path = run_dir / SELECTED
    selected = json.loads(selected_path.read_text()) if selected_path.is_file() else None
    if selected is not None and selected.get("segment", run_segment) != run_segment:
        raise UserError(
            f"{selected_path} is for segment {selected.get('segment')!r}; expected "
            f"{run_segment!r} like the run's config.toml"
        )
    return RunData(run_dir, config, settings, study, manifest, selected)
