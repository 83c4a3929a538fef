"""The uncertainty analysis of a population run, member by member, and what each identifies.

A population run (``pedopt optimise --per-specimen``, :mod:`pedopt.population.layout`)
holds one ordinary run per member: the study fitted to the population's corridor and one
fit per specimen. :func:`analyse_population` runs the single-run analysis
(:func:`~pedopt.uncertainty.pipeline.run_uncertainty`) on each, into that member's own
``uncertainty/`` folder; with ``resume`` a finished member is kept as it is and an
interrupted one continues from its checkpoints. :func:`write_identifiability` then puts
the members' identifiability tables side by side in the population folder:

* :data:`LONG` (:data:`LONG_COLUMNS`): every member's verdict per variable;
* :data:`SUMMARY` (:data:`SUMMARY_COLUMNS`): per variable, the corridor fit's verdict and
  near-optimal spread, how many specimens identify it, their median spread, and how many
  specimens' near-optimal sets are narrower than the corridor fit's.

The question it answers (issue 23): does one specimen's own curve identify, or at least
narrow, what the averaged corridor leaves free?
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pedopt.errors import UserError
from pedopt.io import atomic_write_csv
from pedopt.population.layout import Member, read_population
from pedopt.rundir import RunData, open_run
from pedopt.uncertainty import files
from pedopt.uncertainty.pipeline import STAGES, Analysis, run_uncertainty
from pedopt.uncertainty.settings import UncertaintySettings, failure_scatter

LONG = "identifiability.csv"
SUMMARY = "identifiability_summary.csv"
LONG_COLUMNS = (
    "member",
    "variable",
    "unit",
    "identified",
    "st_local_max",
    "near_spread",
    "selected_unit",
    "reason",
)
"""``identifiability.csv``: member ('corridor' or the specimen id), then the columns of the
member's own ``uncertainty/identifiability.csv`` of the same names."""
SUMMARY_COLUMNS = (
    "variable",
    "unit",
    "corridor_identified",
    "corridor_near_spread",
    "specimens_identified",
    "specimens",
    "specimen_near_spread_median",
    "specimens_tighter",
)
"""``identifiability_summary.csv``, one row per variable: the corridor fit's verdict and
near-optimal spread (unit-range fraction, 5-95 %), the specimens whose verdict is 'yes', the
specimens analysed, their median near-optimal spread, and the specimens whose spread is
smaller than the corridor fit's (empty without a corridor fit)."""

CORRIDOR = "corridor"
"""The ``member`` value of the corridor fit (specimens go by their id)."""

SettingsFor = Callable[[RunData, Path], UncertaintySettings]
"""The analysis settings of one member: its run and its ``uncertainty/`` folder."""


@dataclass(frozen=True)
class MemberResult:
    """What became of one member: analysed, kept (finished, ``resume``) or skipped."""

    member: Member
    name: str
    label: str
    status: str
    note: str = ""
    identifiability: pd.DataFrame | None = None


class _Prefixed:
    """The analysis's progress lines with the member in front (``force`` passed on)."""

    def __init__(self, progress: Callable[..., None], prefix: str) -> None:
        self.progress = progress
        self.prefix = prefix

    def __call__(self, message: str, *, force: bool = False) -> None:
        self.progress(f"{self.prefix}{message}", force=force)


def finished(run_dir: str | os.PathLike) -> bool:
    """Whether ``run_dir/uncertainty/`` holds a finished analysis (every stage, every file)."""
    folder = Path(run_dir) / files.FOLDER
    state = folder / files.CHECKPOINT / files.STATE
    if not state.is_file() or not all((folder / f).is_file() for f in files.OUTPUTS):
        return False
    return set(STAGES) <= set(json.loads(state.read_text()).get("done", []))


def _open_member(member: Member) -> tuple[RunData | None, str]:
    """The member's finished run, or None and why it cannot be analysed."""
    try:
        run = open_run(member.run)
        run.require_selected()
    except (UserError, FileNotFoundError, NotADirectoryError) as exc:
        return None, str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return run, ""


def analyse_population(  # noqa: PLR0913 - the options of `pedopt uncertainty`, passed on
    path: str | os.PathLike,
    settings_for: SettingsFor,
    *,
    jobs: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    progress: Callable[..., None],
    after_member: Callable[[Path], None] | None = None,
) -> list[MemberResult]:
    """Analyse every member of the population run at ``path``, in ``Population.members`` order.

    Every member is checked before any work: a member whose run is missing or unfinished
    is skipped (said in one line), a study without a failure-moment scatter is refused,
    and so is an existing analysis without ``resume``. ``after_member(run_dir)`` is called
    after each member analysed here (the command renders the member's report with it).
    """
    population = read_population(path)
    members = population.members
    if not members:
        raise UserError(f"{population.dir}: the population manifest lists no members")
    n = len(members)
    if any(s.id == CORRIDOR for s in population.specimens):
        raise UserError(
            f"{population.dir}: a specimen is named {CORRIDOR!r}, the corridor fit's name in "
            f"{LONG}; expected another specimen id"
        )
    plan: list[tuple[Member, str, str, RunData | None, UncertaintySettings | None, str]] = []
    for i, member in enumerate(members):
        is_corridor = member is population.corridor
        name = CORRIDOR if is_corridor else member.id
        label = f"{'corridor fit' if is_corridor else 'specimen ' + member.id} ({i + 1}/{n})"
        run, why = _open_member(member)
        settings = None
        if run is not None:
            failure_scatter(run.study)  # the study's, so every member's: refused now
            folder = member.run / files.FOLDER
            if not resume and (folder / files.CONFIG).is_file():
                raise FileExistsError(
                    f"{folder} holds an uncertainty analysis; pass --resume to continue (or "
                    "keep) the population's analyses, or remove the folder to start again"
                )
            settings = settings_for(run, folder)  # a bad option value: refused now
        plan.append((member, name, label, run, settings, why))
    results = []
    for member, name, label, run, settings, why in plan:
        if run is None or settings is None:
            note = f"{why} (manifest status {member.status})"
            progress(f"{label}: skipped: {note}", force=True)
            results.append(MemberResult(member, name, label, "skipped", note))
            continue
        folder = member.run / files.FOLDER
        if resume and finished(member.run):
            # the check a resume makes (same settings, same run), without rewriting a file
            kept = Analysis(run, settings, jobs=jobs, scheduler=scheduler, progress=progress)
            try:
                kept.open(resume=True)
            finally:
                kept.evaluator.close()
            progress(f"{label}: finished analysis kept ({folder})", force=True)
            table = pd.read_csv(folder / files.IDENTIFIABILITY)
            results.append(MemberResult(member, name, label, "kept", "", table))
            continue
        progress(
            f"{label}: {settings.profile} profile, {settings.seeds} seeds, corridor scatter "
            f"{settings.corridor_scatter}, into {folder}",
            force=True,
        )
        result = run_uncertainty(
            member.run,
            settings,
            jobs=jobs,
            scheduler=scheduler,
            resume=resume,
            progress=_Prefixed(progress, f"{label}: "),
        )
        if after_member is not None:
            after_member(member.run)
        results.append(MemberResult(member, name, label, "analysed", "", result.identifiability))
    return results


def long_table(results: list[MemberResult]) -> pd.DataFrame:
    """Every analysed (or kept) member's identifiability rows, the member first."""
    text = {"unit": object, "reason": object}
    frames = [
        # a table read back from CSV has NaN where the analysis wrote "" (a unitless variable)
        r.identifiability.assign(member=r.name)[list(LONG_COLUMNS)]
        .astype(text)
        .fillna({c: "" for c in text})
        for r in results
        if r.identifiability is not None
    ]
    if not frames:
        return pd.DataFrame(columns=list(LONG_COLUMNS))
    return pd.concat(frames, ignore_index=True)


def summary_table(long: pd.DataFrame) -> pd.DataFrame:
    """Per variable (in the members' order): the corridor fit against the specimens."""
    rows = []
    for variable in dict.fromkeys(long["variable"]):
        rows_v = long[long["variable"] == variable]
        corridor = rows_v[rows_v["member"] == CORRIDOR]
        specimens = rows_v[rows_v["member"] != CORRIDOR]
        spread = specimens["near_spread"].to_numpy(dtype=float)
        finite = spread[np.isfinite(spread)]
        row: dict[str, Any] = {
            "variable": variable,
            "unit": rows_v["unit"].iloc[0],
            "corridor_identified": corridor["identified"].iloc[0] if len(corridor) else "",
            "corridor_near_spread": float(corridor["near_spread"].iloc[0])
            if len(corridor)
            else math.nan,
            "specimens_identified": int((specimens["identified"] == "yes").sum()),
            "specimens": len(specimens),
            "specimen_near_spread_median": float(np.median(finite)) if len(finite) else math.nan,
            "specimens_tighter": pd.NA,
        }
        reference = row["corridor_near_spread"]
        if math.isfinite(reference):
            # a specimen with no spread to judge (NaN) is not counted as tighter
            row["specimens_tighter"] = int(np.sum(finite < reference))
        rows.append(row)
    frame = pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))
    return frame.astype({"specimens_tighter": "Int64"})


def write_identifiability(
    path: str | os.PathLike, results: list[MemberResult]
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Write :data:`LONG` and :data:`SUMMARY` into the population folder; return both."""
    long = long_table(results)
    if long.empty:
        raise UserError(
            f"{path}: no member could be analysed (every run missing or unfinished); "
            "expected finished runs under specimens/<id>/ or corridor/"
        )
    summary = summary_table(long)
    atomic_write_csv(Path(path) / LONG, long)
    atomic_write_csv(Path(path) / SUMMARY, summary)
    return long, summary


def _spread(value: float) -> str:
    return f"{value:.2f}" if math.isfinite(value) else "-"


def _summary_rows(summary: pd.DataFrame) -> list[tuple[str, ...]]:
    """Variable, corridor verdict and spread, specimens identified, their median spread,
    specimens tighter than the corridor fit."""
    out = []
    for r in summary.itertuples(index=False):
        verdict = str(r.corridor_identified) if isinstance(r.corridor_identified, str) else ""
        corridor = f"{verdict} ({_spread(r.corridor_near_spread)})" if verdict else "-"
        tighter = "-" if pd.isna(r.specimens_tighter) else f"{int(r.specimens_tighter)}"
        out.append(
            (
                str(r.variable),
                corridor,
                f"{r.specimens_identified}/{r.specimens}",
                _spread(float(r.specimen_near_spread_median)),
                tighter if tighter == "-" else f"{tighter}/{r.specimens}",
            )
        )
    return out


def summary_text(summary: pd.DataFrame) -> str:
    """The compact table ``pedopt uncertainty`` prints for a population run."""
    head = ("variable", "corridor fit (spread)", "specimens identified", "median spread", "tighter")
    rows = _summary_rows(summary)
    widths = [max(len(x) for x in col) for col in zip(head, *rows, strict=True)]
    lines = [
        "  ".join(x.ljust(w) for x, w in zip(row, widths, strict=True)).rstrip()
        for row in (head, *rows)
    ]
    return "\n".join(lines)


def identifiability_markdown(path: str | os.PathLike) -> str:
    """A Markdown table of ``identifiability_summary.csv`` (a population folder or the file)."""
    path = Path(path)
    csv = path / SUMMARY if path.is_dir() else path
    if not csv.is_file():
        raise FileNotFoundError(
            f"{csv}: no such file; expected the {SUMMARY} `pedopt uncertainty` writes into a "
            "population run"
        )
    summary = pd.read_csv(csv, dtype={"variable": str, "unit": str, "corridor_identified": str})
    missing = [c for c in SUMMARY_COLUMNS if c not in summary.columns]
    if missing:
        raise UserError(f"{csv}: lacks the columns {', '.join(missing)}")
    summary["corridor_identified"] = summary["corridor_identified"].fillna("")
    head = (
        "variable",
        "corridor fit: identified (near-optimal spread)",
        "specimens identified",
        "specimens' median spread",
        "specimens tighter than the corridor fit",
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(row) + " |" for row in _summary_rows(summary)]
    return "\n".join(lines) + "\n"


__all__ = [
    "CORRIDOR",
    "LONG",
    "LONG_COLUMNS",
    "SUMMARY",
    "SUMMARY_COLUMNS",
    "MemberResult",
    "analyse_population",
    "finished",
    "identifiability_markdown",
    "long_table",
    "summary_table",
    "summary_text",
    "write_identifiability",
]
