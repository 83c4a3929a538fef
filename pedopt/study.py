"""A calibration study: one model file, its configurations (rig + corridor each), the space.

A study file (docs/rigs-and-studies.md, "Study files") binds a segment model to one or more
configurations, each a rig file with an optional loading position and a
corridor. ``leg`` and ``thigh`` name the shipped studies in ``configs/studies/``.
Configurations whose corridor is absent from the corridor folder are left out,
so a folder holding any non-empty subset of a study's corridors can be fitted.

A study also owns what belongs to its test series rather than to the optimiser: the f2
target (``[objectives]``), extra bounds (``[bounds]``, restraint stiffness in Nm/rad), the
skin's bottoming-out point (``[skin]``) and each configuration's failure-moment scatter
for ``pedopt uncertainty`` (``[failure_scatter.NAME]``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pedopt.config import config_dir, load_toml
from pedopt.corridors import Corridor, default_corridor_dir, load_corridor
from pedopt.errors import UserError
from pedopt.fields import ModelFileError, check_fields, choice, number
from pedopt.model.segment import SegmentModel, load_segment
from pedopt.model.space import ParameterSpace
from pedopt.objectives import F2_CHOICES, SCHREIBER_RATIO, SCHREIBER_SOURCE, ObjectiveSettings
from pedopt.sim.rig import Rig, RigSpec, build_rig, load_rig_spec
from pedopt.sim.simulate import auto_step, max_ram_speed, output_interval_for, time_to_travel
from pedopt.sim.types import DEFAULT_OUTPUT_INTERVAL_S, SimOptions
from pedopt.vocab import LOCATIONS, SEGMENTS

if TYPE_CHECKING:
    from pedopt.optimise.settings import OptimiseSettings

DEFAULT_TRAVEL_MARGIN_M = 0.002
DEFAULT_DT_S = SimOptions.dt  # the options' own default step (1e-5 s, the paper's Euler step)
AUTO = "auto"  # dt that follows the impactor's speed (pedopt.sim.simulate.auto_step)
SPEED_TOLERANCE = 0.02
"""A corridor's stated test speed and its rig's speed may differ by this fraction."""


@dataclass(frozen=True)
class StudyObjectives:
    """The study's own f2: a target ratio with its source, or f2 off (``None``: the profile's)."""

    target_ratio: float | None = None
    target_source: str = ""
    f2: str | None = None


@dataclass(frozen=True)
class FailureScatter:
    """A configuration's failure-moment scatter (Nm), the spread of its 50%-risk target."""

    sd_Nm: float
    mean_Nm: float
    n: int
    source: str


@dataclass
class Study:
    """Everything needed to score designs of one model against its corridors."""

    segment: str
    model: SegmentModel
    corridors: dict[str, Corridor]
    space: ParameterSpace
    rigs: dict[str, Rig]
    corridor_dir: Path
    travel_margin_m: float = DEFAULT_TRAVEL_MARGIN_M
    source_path: Path | None = None
    skipped: list[str] = field(default_factory=list)
    objectives: StudyObjectives = field(default_factory=StudyObjectives)
    failure_scatter: dict[str, FailureScatter] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def configurations(self) -> list[str]:
        return list(self.corridors)

    def objective_settings(self, base: ObjectiveSettings) -> ObjectiveSettings:
        """The optimiser profile's objectives with the study's own target and f2 in place."""
        o = self.objectives
        changes: dict[str, Any] = {}
        if o.target_ratio is not None:
            changes["target_ratio"] = o.target_ratio
        if o.f2 is not None:
            changes["f2"] = o.f2
        return replace(base, **changes) if changes else base

    def ratio_source(self, settings: ObjectiveSettings) -> str:
        """Where the f2 target ``settings.target_ratio`` comes from, in words.

        Schreiber et al.'s figure is a whole-leg one: it is named only for a leg or thigh
        study whose target is 1.69 and that states none of its own.
        """
        if self.objectives.target_ratio == settings.target_ratio:
            return self.objectives.target_source
        if self.segment in SEGMENTS and settings.target_ratio == SCHREIBER_RATIO:
            return SCHREIBER_SOURCE
        return (
            "the optimiser profile's target_ratio; the study states no [objectives] "
            "target_ratio and target_source of its own"
        )

    def ratio_label(self, settings: ObjectiveSettings) -> str:
        """A short name of the target for tables and plot legends."""
        source = self.ratio_source(settings)
        if source == SCHREIBER_SOURCE:
            return "Schreiber"
        stated = self.objectives.target_ratio == settings.target_ratio
        return "study target" if stated else "profile target"

    def ratio_text(self, settings: ObjectiveSettings) -> str:
        """One phrase for reports: the target and its source, or that f2 is off."""
        target = f"target {settings.target_ratio:g} ({self.ratio_source(settings)})"
        if settings.f2 == "none":
            return f'f2 off (single-objective search, f2 = "none"); {target}, not optimised'
        return target

    def describe(self) -> str:
        """One line: which configurations this study fits, and with what (the CLI prints it).

        A corridor folder may hold any non-empty subset of a study's configurations.
        """
        fitted = ", ".join(f"{n} ({c.kind}, {c.provenance})" for n, c in self.corridors.items())
        total = len(self.corridors) + len(self.skipped)
        line = (
            f"fitting {len(self.corridors)} of {total} {self.segment} configurations from "
            f"{self.corridor_dir}: {fitted}"
        )
        parts = [line, *self.notes]
        if self.skipped:
            parts.append(f"not in the folder: {', '.join(self.skipped)}")
        return "; ".join(parts)

    def sim_options(self, name: str, **changes: Any) -> SimOptions:
        """Options for one configuration: run to its corridor's end plus a margin.

        Without a ``dt`` (or with ``dt = "auto"``) the step follows the impactor's speed
        (:meth:`auto_step`). Without an ``output_interval`` the histories are sampled every
        1e-4 s, or finer for a corridor too short to get 200 samples so
        (:meth:`output_interval`).
        """
        corridor = self.corridors[name]
        kwargs: dict[str, Any] = {"travel": corridor.max_deflection_m + self.travel_margin_m}
        kwargs.update(changes)
        if kwargs.get("dt", AUTO) == AUTO:
            interval = kwargs.get("output_interval", DEFAULT_OUTPUT_INTERVAL_S)
            kwargs["dt"] = self.auto_step(name, interval, kwargs.get("ram_speed"))
        if "output_interval" not in kwargs:
            kwargs["output_interval"] = self.output_interval(
                name, DEFAULT_OUTPUT_INTERVAL_S, **kwargs
            )
        return SimOptions(**kwargs)

    def auto_step(self, name: str, interval_s: float, ram_speed: float | None = None) -> float:
        """The step ``dt = "auto"`` takes on one configuration (:func:`auto_step`): from
        the fastest the impactor moves there, as a whole division of ``interval_s``."""
        return auto_step(max_ram_speed(self.rigs[name].spec, ram_speed), interval_s)

    def corridor_duration(
        self, name: str, ram_speed: float | None = None, ram_ramp_time: float | None = None
    ) -> float:
        """How long the test lasts over the corridor (s): a time corridor's span, else the
        time the impactor takes to reach the corridor's last deflection."""
        corridor = self.corridors[name]
        if corridor.abscissa == "time":
            return float(corridor.x_si[-1])
        spec = self.rigs[name].spec
        return time_to_travel(spec, corridor.max_deflection_m, ram_speed, ram_ramp_time)

    def output_interval(self, name: str, ceiling_s: float, **options: Any) -> float:
        """``ceiling_s``, or finer so the corridor gets 200 samples (:func:`output_interval_for`).

        ``options`` are the simulation options about to be used (``dt``, ``ram_speed``,
        ``ram_ramp_time``; others are ignored).
        """
        duration = self.corridor_duration(
            name, options.get("ram_speed"), options.get("ram_ramp_time")
        )
        return output_interval_for(duration, float(options.get("dt", DEFAULT_DT_S)), ceiling_s)

    def options_from_settings(
        self, name: str, settings: OptimiseSettings, **changes: Any
    ) -> SimOptions:
        """The one place optimiser settings become simulation options (run, injury, bench)."""
        s = settings.simulation
        kwargs: dict[str, Any] = {
            "dt": settings.dt_s,
            "engine": s.engine,
            "moment_support": s.moment_support,
        }
        kwargs.update(changes)
        if kwargs["dt"] == AUTO:
            kwargs["dt"] = self.auto_step(name, settings.output_interval_s, kwargs.get("ram_speed"))
        if "output_interval" not in kwargs:
            kwargs["output_interval"] = self.output_interval(
                name, settings.output_interval_s, **kwargs
            )
        return self.sim_options(name, **kwargs)


def bottoming_out_m(corridors: dict[str, Corridor]) -> float:
    """The skin's fixed second point: the corridors' bottoming-out deflection (their mean).

    One skin characteristic serves all of a model's configurations, so corridors that
    disagree by more than 1 mm are refused rather than averaged.
    """
    values = np.array([c.bottoming_out_m for c in corridors.values()])
    if np.ptp(values) > 1e-3:
        listing = ", ".join(f"{n} {c.bottoming_out_mm:g} mm" for n, c in corridors.items())
        raise UserError(
            f"corridors of one segment must share the bottoming-out deflection within 1 mm "
            f"(one skin characteristic per segment); got {listing}; expected them to agree, "
            "or the study to choose: [skin] bottoming_out_mm = ... or "
            'bottoming_out_from = "CONFIGURATION"'
        )
    return float(values.mean())


def study_path(segment_or_path: str | os.PathLike) -> Path:
    """``configs/studies/<segment>.toml`` for a shipped segment, else the path itself."""
    text = str(segment_or_path)
    if text in SEGMENTS:
        return config_dir() / "studies" / f"{text}.toml"
    return Path(segment_or_path)


STUDY_OPTIONAL = [
    "rig",
    "description",
    "optimiser",
    "profile",
    "objectives",
    "bounds",
    "skin",
    "failure_scatter",
]
FAILURE_KEYS = ["sd_Nm", "mean_Nm", "n", "source"]


def _text(value: Any, path: Path, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ModelFileError(path, where, f"{value!r}; expected a non-empty text in quotes")
    return value.strip()


def _objectives(raw: dict[str, Any], path: Path) -> StudyObjectives:
    """``[objectives]``: ``target_ratio`` with its ``target_source``, and/or ``f2``."""
    if "objectives" not in raw:
        return StudyObjectives()
    table = check_fields(
        raw["objectives"], path, "objectives", [], ["target_ratio", "target_source", "f2"]
    )
    f2 = choice(table["f2"], F2_CHOICES, path, "objectives.f2") if "f2" in table else None
    if "target_ratio" not in table:
        if "target_source" in table:
            raise ModelFileError(
                path, "objectives.target_source", "given without target_ratio; expected both"
            )
        return StudyObjectives(f2=f2)
    ratio = number(table["target_ratio"], path, "objectives.target_ratio", positive=True)
    if "target_source" not in table:
        raise ModelFileError(
            path,
            "objectives",
            "target_ratio needs target_source: where the dynamic/static ratio comes from "
            '(a citation, or "assumption: ...")',
        )
    return StudyObjectives(
        ratio, _text(table["target_source"], path, "objectives.target_source"), f2
    )


def _failure_scatter(
    raw: dict[str, Any], path: Path, corridors: dict[str, Corridor], names: list[str]
) -> dict[str, FailureScatter]:
    """``[failure_scatter.NAME]``: numbers with their source, or ``from = "corridor"``.

    ``from = "corridor"`` reads the ``[build.failure]`` table that ``corridors build
    --cut-at-failure`` writes into the corridor's sidecar (its specimens' failure points).
    Configurations not fitted (no corridor in the folder) are passed over.
    """
    tables = raw.get("failure_scatter", {})
    if not isinstance(tables, dict):
        raise ModelFileError(path, "failure_scatter", "expected [failure_scatter.NAME] tables")
    out: dict[str, FailureScatter] = {}
    for name, table in tables.items():
        where = f"failure_scatter.{name}"
        if name not in names:
            raise ModelFileError(
                path, where, f"{name!r} is not a configuration of the study ({', '.join(names)})"
            )
        if isinstance(table, dict) and "from" in table:
            check_fields(table, path, where, ["from"])
            choice(table["from"], ("corridor",), path, f"{where}.from")
            if name in corridors:
                out[name] = _scatter_from_corridor(corridors[name], path, where)
            continue
        check_fields(table, path, where, FAILURE_KEYS)
        n = table["n"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise ModelFileError(path, f"{where}.n", f"{n!r}; expected an integer >= 2")
        if name in corridors:
            out[name] = FailureScatter(
                number(table["sd_Nm"], path, f"{where}.sd_Nm", positive=True),
                number(table["mean_Nm"], path, f"{where}.mean_Nm", positive=True),
                n,
                _text(table["source"], path, f"{where}.source"),
            )
    return out


def _scatter_from_corridor(corridor: Corridor, path: Path, where: str) -> FailureScatter:
    failure = corridor.build.get("failure") if isinstance(corridor.build, dict) else None
    keys = ("method", "moment_method", "n", "moment_mean_Nm", "moment_sd_Nm")
    if not isinstance(failure, dict) or any(k not in failure for k in keys):
        raise ModelFileError(
            path,
            f"{where}.from",
            f"the corridor sidecar {Path(corridor.source_path).with_suffix('.toml')} has no "
            f"[build.failure] table with {', '.join(keys)}; expected a corridor built with "
            "--cut-at-failure, or sd_Nm, mean_Nm, n and source here",
        )
    sidecar = Path(corridor.source_path).with_suffix(".toml")
    n, sd, mean = failure["n"], failure["moment_sd_Nm"], failure["moment_mean_Nm"]
    ok_n = isinstance(n, int) and not isinstance(n, bool) and n >= 2
    ok_values = all(
        isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) and v > 0
        for v in (sd, mean)
    )
    if not (ok_n and ok_values):
        raise ModelFileError(
            path,
            f"{where}.from",
            f"{sidecar} [build.failure]: n = {n!r}, moment_mean_Nm = {mean!r}, moment_sd_Nm = "
            f"{sd!r}; expected n >= 2 specimens and a mean and SD > 0",
        )
    return FailureScatter(
        float(sd),
        float(mean),
        int(n),
        f"the failure points of {sidecar} [build.failure] ({failure['method']}; moment "
        f"{failure['moment_method']}; n = {n}, SD with ddof = 1)",
    )


STIFFNESS_KEY = "restraint_stiffness_Nm_per_rad"
PAD_KEY = "pad_stress_scale"


def _stiffness(raw: dict[str, Any], path: Path, model: SegmentModel) -> dict[str, Any]:
    """``[bounds] restraint_stiffness_Nm_per_rad``: restraint -> its stiffness range(s).

    ``[lo, hi]`` applies to every segment of every restraint; a list of ``[lo, hi]`` pairs
    gives one per free segment; a table ``{j1 = [lo, hi], ...}`` gives them per restraint
    (the others keep the model's moment-increment bounds). Nm/rad: how bone stiffness is
    reported.
    """
    if "bounds" not in raw:
        return {}
    table = check_fields(raw["bounds"], path, "bounds", [], [STIFFNESS_KEY, PAD_KEY])
    if STIFFNESS_KEY not in table:
        return {}
    value = table[STIFFNESS_KEY]
    return value if isinstance(value, dict) else dict.fromkeys(model.restraint_names, value)


def _pad(
    raw: dict[str, Any], path: Path, model: SegmentModel, specs: dict[str, tuple[RigSpec, str]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``[bounds] pad_stress_scale = [lo, hi]``: the rig's pad as a variable (no skin trick).

    The factor scales the pad's stress table; its penetrations stay the rig's. One pad for
    every configuration, so their rigs must carry the same pad table.
    """
    bounds_table = raw.get("bounds")
    value = bounds_table.get(PAD_KEY) if isinstance(bounds_table, dict) else None
    if value is None:
        return None
    where = f"bounds.{PAD_KEY}"
    if model.skin is not None:
        raise ModelFileError(
            path, where, f"the model {model.source_path} has skin; a pad variable needs none"
        )
    try:
        bounds = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        bounds = np.empty(0)
    if bounds.shape != (2,) or not np.all(np.isfinite(bounds)) or not 0 < bounds[0] < bounds[1]:
        raise ModelFileError(path, where, f"{value!r}; expected [low, high] with 0 < low < high")
    pads = {n: s.pad for n, (s, _) in specs.items()}
    first = next(iter(pads.values()))
    for name, pad in pads.items():
        same = pad is not None and all(
            np.array_equal(pad[k], first[k]) for k in ("penetration_m", "stress_Pa")
        )
        if not same:
            raise ModelFileError(
                path,
                where,
                f"configuration {name}'s rig has no pad or another pad table; expected one pad "
                "table shared by every configuration",
            )
    return (
        np.asarray(first["penetration_m"], float),
        np.asarray(first["stress_Pa"], float),
        bounds,
    )


def _skin_point(
    raw: dict[str, Any], path: Path, model: SegmentModel, corridors: dict[str, Corridor]
) -> tuple[float | None, str]:
    """The skin's fixed second point (m) and a note saying which value is used and why.

    ``[skin] bottoming_out_mm`` sets it, ``bottoming_out_from = "CONFIG"`` takes one
    configuration's corridor value; otherwise the corridors' mean (within 1 mm).
    """
    if model.skin is None:
        if "skin" in raw:
            raise ModelFileError(
                path, "skin", f"the model {model.source_path} has no skin; expected no [skin]"
            )
        return None, ""
    if "skin" not in raw:
        value = bottoming_out_m(corridors)
        names = ", ".join(corridors)
        return value, (
            f"skin's second point at {value * 1e3:g} mm penetration: the mean bottoming-out "
            f"deflection of the corridors ({names})"
        )
    table = check_fields(raw["skin"], path, "skin", [], ["bottoming_out_mm", "bottoming_out_from"])
    if len(table) != 1:
        raise ModelFileError(
            path, "skin", "expected exactly one of bottoming_out_mm or bottoming_out_from"
        )
    if "bottoming_out_mm" in table:
        mm = number(table["bottoming_out_mm"], path, "skin.bottoming_out_mm", positive=True)
        return mm * 1e-3, f"skin's second point at {mm:g} mm penetration: the study's [skin]"
    name = table["bottoming_out_from"]
    if name not in corridors:
        raise ModelFileError(
            path,
            "skin.bottoming_out_from",
            f"{name!r}; expected one of the fitted configurations ({', '.join(corridors)})",
        )
    mm = corridors[name].bottoming_out_mm
    return mm * 1e-3, (
        f"skin's second point at {mm:g} mm penetration: the bottoming-out deflection of "
        f"{name}'s corridor (the study's [skin] bottoming_out_from)"
    )


def study_optimiser(segment_or_path: str | os.PathLike) -> tuple[Path | None, str | None]:
    """The optimiser settings file and profile a study names (``None`` where it names none)."""
    path = study_path(segment_or_path)
    raw = load_toml(path)
    check_fields(raw, path, "", ["model", "configurations"], STUDY_OPTIONAL)
    settings = raw.get("optimiser")
    profile = raw.get("profile")
    if profile is not None and not isinstance(profile, str):
        raise ModelFileError(path, "profile", f"{profile!r} is not a profile name")
    return (
        _resolve(path.parent, settings, path, "optimiser") if settings is not None else None,
        profile,
    )


def _resolve(base: Path, value: Any, path: Path, where: str) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise ModelFileError(path, where, f"{value!r} is not a file path")
    p = Path(value)
    return p if p.is_absolute() else (base / p)


def _check_corridor(corridor: Corridor, rig: RigSpec, location: str, path: Path) -> None:
    """A corridor must describe the test its rig simulates."""
    if location and corridor.location and corridor.location != location:
        raise ModelFileError(
            path,
            f"configurations.{corridor.name}",
            f"the corridor {corridor.source_path} is at {corridor.location!r}, the "
            f"configuration at {location!r}",
        )
    stated = "quantity" in rig.raw.get("measurement", {})
    if stated and rig.quantity != corridor.quantity:
        raise ModelFileError(
            path,
            f"configurations.{corridor.name}",
            f"the rig {rig.source_path} measures {rig.quantity} ([measurement] quantity), the "
            f"corridor {corridor.source_path} holds {corridor.quantity}: expected the same",
        )
    speed = getattr(corridor, "ram_speed_m_s", None)
    if rig.speed_m_s is not None and speed:
        if abs(speed - rig.speed_m_s) > SPEED_TOLERANCE * rig.speed_m_s:
            raise ModelFileError(
                path,
                f"configurations.{corridor.name}",
                f"the corridor {corridor.source_path} was measured at {speed:g} m/s, the rig "
                f"{rig.source_path} runs at {rig.speed_m_s:g} m/s",
            )


def load_study(
    segment: str | os.PathLike,
    *,
    corridor_dir: str | os.PathLike | None = None,
    model_path: str | os.PathLike | None = None,
    travel_margin_m: float = DEFAULT_TRAVEL_MARGIN_M,
) -> Study:
    """Load and cross-check a study: a shipped segment name or a study file.

    ``corridor_dir`` replaces the folder in which configurations without an explicit
    ``corridor`` file are looked up (default: the shipped ``corridors/``);
    ``model_path`` replaces the study's model file (a run directory records both).
    """
    # absolute: a run directory records these paths, and is reopened from anywhere
    path = study_path(segment).absolute()
    raw = load_toml(path)
    check_fields(raw, path, "", ["model", "configurations"], STUDY_OPTIONAL)
    base = path.parent
    model_file = (
        Path(model_path).absolute()
        if model_path is not None
        else _resolve(base, raw["model"], path, "model")
    )
    shipped = str(segment) in SEGMENTS
    model = load_segment(str(segment) if shipped else model_file.stem, model_file)
    directory = Path(corridor_dir) if corridor_dir is not None else default_corridor_dir()
    directory = directory.absolute()
    if corridor_dir is not None and not directory.is_dir():
        raise FileNotFoundError(f"corridor directory {directory} does not exist")
    items = raw["configurations"]
    if not isinstance(items, list) or not items:
        raise ModelFileError(path, "configurations", "expected at least one [[configurations]]")
    corridors: dict[str, Corridor] = {}
    specs: dict[str, tuple[RigSpec, str]] = {}
    skipped = []
    for i, item in enumerate(items):
        where = f"configurations[{i}]"
        check_fields(item, path, where, ["name"], ["rig", "location", "corridor", "position"])
        name = str(item["name"])
        if name in specs or name in skipped:
            raise ModelFileError(path, where, f"configuration {name!r} appears twice")
        rig_value = item.get("rig", raw.get("rig"))
        if rig_value is None:
            raise ModelFileError(path, where, "no rig: give rig here or at the top of the file")
        spec = load_rig_spec(_resolve(base, rig_value, path, f"{where}.rig"))
        location = str(item.get("location", ""))
        if location and location not in LOCATIONS:
            raise ModelFileError(
                path, f"{where}.location", f"{location!r}; expected one of {', '.join(LOCATIONS)}"
            )
        if "position" in item:
            spec = spec.with_position(item["position"])
        if "corridor" in item and corridor_dir is None:
            csv = _resolve(base, item["corridor"], path, f"{where}.corridor")
            if not csv.is_file():
                raise ModelFileError(path, f"{where}.corridor", f"{csv} does not exist")
        else:
            csv = directory / f"{name}.csv"
            if not csv.is_file():
                skipped.append(name)
                continue
        corridor = load_corridor(csv)
        _check_corridor(corridor, spec, location, path)
        corridors[name] = corridor
        specs[name] = (spec, location)
    if not corridors:
        raise UserError(
            f"none of the study's configurations ({', '.join(skipped)}) has a corridor in "
            f"{directory}; expected <configuration>.csv and .toml there"
        )
    objectives = _objectives(raw, path)
    names = [str(item.get("name")) for item in items]
    scatter = _failure_scatter(raw, path, corridors, names)
    skin_m, skin_note = _skin_point(raw, path, model, corridors)
    pad = _pad(raw, path, model, specs)
    space = ParameterSpace(
        model,
        skin_m,
        _stiffness(raw, path, model),
        stiffness_where=f"{path}: bounds.{STIFFNESS_KEY}",
        pad=pad,
    )
    rigs = {
        name: build_rig(model, spec, configuration=name, location=location)
        for name, (spec, location) in specs.items()
    }
    notes = [skin_note] if skin_note else []
    if pad is not None:
        # the simulator takes a pad-less rig's contact tables from each design's characteristics
        empty = np.empty(0)
        rigs = {n: replace(r, pad_xs=empty, pad_ys=empty) for n, r in rigs.items()}
        notes.append(
            f"the pad is a variable: pad_stress_scale in [{pad[2][0]:g}, {pad[2][1]:g}] times "
            "the rig's pad stress table"
        )
    return Study(
        model.segment,
        model,
        corridors,
        space,
        rigs,
        directory,
        travel_margin_m,
        source_path=path,
        skipped=skipped,
        objectives=objectives,
        failure_scatter=scatter,
        notes=notes,
    )
