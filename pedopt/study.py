"""A calibration study: one model file, its configurations (rig + corridor each), the space.

A study file (docs/rigs-and-studies.md, "Study files") binds a segment model to one or more
configurations, each a rig file with an optional loading position and a
corridor. ``leg`` and ``thigh`` name the shipped studies in ``configs/studies/``.
Configurations whose corridor is absent from the corridor folder are left out,
so a folder holding any non-empty subset of a study's corridors can be fitted.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pedopt.config import config_dir, load_toml
from pedopt.corridors import Corridor, default_corridor_dir, load_corridor
from pedopt.errors import UserError
from pedopt.fields import ModelFileError, check_fields
from pedopt.model.segment import SegmentModel, load_segment
from pedopt.model.space import ParameterSpace
from pedopt.sim.rig import Rig, RigSpec, build_rig, load_rig_spec
from pedopt.sim.simulate import output_interval_for, time_to_travel
from pedopt.sim.types import DEFAULT_OUTPUT_INTERVAL_S, SimOptions
from pedopt.vocab import LOCATIONS, SEGMENTS

if TYPE_CHECKING:
    from pedopt.optimise.settings import OptimiseSettings

DEFAULT_TRAVEL_MARGIN_M = 0.002
DEFAULT_DT_S = SimOptions.dt  # the options' own default step (1e-5 s, the paper's Euler step)
SPEED_TOLERANCE = 0.02
"""A corridor's stated test speed and its rig's speed may differ by this fraction."""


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

    @property
    def configurations(self) -> list[str]:
        return list(self.corridors)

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
        return line + (f"; not in the folder: {', '.join(self.skipped)}" if self.skipped else "")

    def sim_options(self, name: str, **changes: Any) -> SimOptions:
        """Options for one configuration: run to its corridor's end plus a margin.

        Without an ``output_interval`` the histories are sampled every 1e-4 s, or finer
        for a corridor too short to get 200 samples so (:meth:`output_interval`).
        """
        corridor = self.corridors[name]
        kwargs: dict[str, Any] = {"travel": corridor.max_deflection_m + self.travel_margin_m}
        kwargs.update(changes)
        if "output_interval" not in kwargs:
            kwargs["output_interval"] = self.output_interval(
                name, DEFAULT_OUTPUT_INTERVAL_S, **kwargs
            )
        return SimOptions(**kwargs)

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
            f"(one skin characteristic per segment); got {listing}"
        )
    return float(values.mean())


def study_path(segment_or_path: str | os.PathLike) -> Path:
    """``configs/studies/<segment>.toml`` for a shipped segment, else the path itself."""
    text = str(segment_or_path)
    if text in SEGMENTS:
        return config_dir() / "studies" / f"{text}.toml"
    return Path(segment_or_path)


STUDY_OPTIONAL = ["rig", "description", "optimiser", "profile"]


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
    space = ParameterSpace(model, bottoming_out_m(corridors) if model.skin is not None else None)
    rigs = {
        name: build_rig(model, spec, configuration=name, location=location)
        for name, (spec, location) in specs.items()
    }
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
    )
