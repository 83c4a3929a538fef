"""The files of a population run directory, and reading one back.

A population run ``RUN/`` (``pedopt optimise --per-specimen``) holds:

* ``population.json`` -- the manifest (:data:`MANIFEST`): ``kind = "population"``, the study,
  the specimen folder, the scaling basis and reference, the stated measurement uncertainty,
  and one entry per specimen with its run folder and status;
* ``inputs/<id>/`` -- what each specimen's calibration was given: its scaled model (and
  rig), its corridor folder and the study that binds them;
* ``specimens/<id>/`` -- one ordinary run directory per specimen (``pedopt report``,
  ``injury``, ``export`` and ``uncertainty`` read each like any run);
* ``corridor/`` -- the same study calibrated to the population's corridor (an ordinary run);
* ``population.csv`` (:data:`POPULATION_COLUMNS`, then per configuration and per variable),
  ``population_summary.csv`` (:data:`SUMMARY_COLUMNS`), ``population.png``, ``report.html``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pedopt.errors import UserError

MANIFEST = "population.json"
POPULATION = "population.csv"
SUMMARY = "population_summary.csv"
FIGURE = "population.png"
REPORT = "report.html"
INPUTS = "inputs"
SPECIMENS = "specimens"
CORRIDOR_RUN = "corridor"
KIND = "population"

POPULATION_COLUMNS = (
    "specimen",
    "status",
    "run",
    "basis",
    "subject",
    "reference",
    "length_factor",
    "mass_factor",
    "f1",
    "f2",
    "iso18571_mean",
    "iso18571_grade",
)
"""The first columns of ``population.csv``; then, per configuration C: ``C_nrms``,
``C_inside``, ``C_iso18571``, ``C_injury_Nm`` (NaN without failure data); then per decision
variable V: ``V`` (the specimen's own, scaled units) and ``V_ref`` (scaled back to the
reference subject: V / length_factor ** k, k the variable unit's exponent)."""

SUMMARY_COLUMNS = (
    "variable",
    "unit",
    "exponent",
    "n",
    "mean_ref",
    "sd_ref",
    "cv",
    "min_ref",
    "max_ref",
    "corridor_ref",
    "corridor_inside",
    "corridor_z",
)
"""``population_summary.csv``: per decision variable, the specimens' back-scaled values
(mean, SD with ddof 1, coefficient of variation SD / |mean|, range), the corridor fit's value
(reference units), whether it lies within the specimens' range, and its distance from the
mean in SDs. Rows ``injury:C`` add the same for each configuration's injury moment (Nm)."""


@dataclass(frozen=True)
class Member:
    """One calibration of a population: a specimen's, or the corridor fit's (id 'corridor')."""

    id: str
    run: Path
    status: str


@dataclass(frozen=True)
class Population:
    """A population run directory, read back."""

    dir: Path
    manifest: dict[str, Any]
    specimens: tuple[Member, ...]
    corridor: Member | None

    @property
    def members(self) -> tuple[Member, ...]:
        """The corridor fit first (when there is one), then the specimens in folder order."""
        return ((self.corridor,) if self.corridor else ()) + self.specimens


def is_population_dir(path: str | os.PathLike) -> bool:
    """Whether ``path`` holds a population manifest."""
    return (Path(path) / MANIFEST).is_file()


def read_population(path: str | os.PathLike) -> Population:
    """The population run at ``path`` (UserError when it is none)."""
    folder = Path(path)
    if not is_population_dir(folder):
        raise UserError(
            f"{folder}: not a population run (no {MANIFEST}); expected the folder of "
            "`pedopt optimise --per-specimen`"
        )
    manifest = json.loads((folder / MANIFEST).read_text())
    if manifest.get("kind") != KIND:
        raise UserError(f"{folder / MANIFEST}: kind {manifest.get('kind')!r}; expected '{KIND}'")
    specimens = tuple(
        Member(str(s["id"]), folder / s["run"], str(s.get("status", "pending")))
        for s in manifest.get("specimens", [])
    )
    corridor = manifest.get("corridor_run")
    member = (
        Member(CORRIDOR_RUN, folder / corridor["run"], str(corridor.get("status", "pending")))
        if corridor
        else None
    )
    return Population(folder, manifest, specimens, member)


__all__ = [
    "CORRIDOR_RUN",
    "FIGURE",
    "INPUTS",
    "MANIFEST",
    "POPULATION",
    "POPULATION_COLUMNS",
    "REPORT",
    "SPECIMENS",
    "SUMMARY",
    "SUMMARY_COLUMNS",
    "Member",
    "Population",
    "is_population_dir",
    "read_population",
]
