"""Optimiser settings as checked dataclasses, and their reading from one profile's table.

A run records the settings it was made with in its ``config.toml``; :mod:`pedopt.rundir`
reads them back through :func:`settings_from_dict`. This module sits below both the run
directory and the optimiser (it imports neither); :mod:`pedopt.optimise.settings` reads a
profile of ``configs/optimise.toml`` into it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from difflib import get_close_matches
from typing import Any, get_type_hints

from pedopt.errors import UserError
from pedopt.objectives import ObjectiveSettings


@dataclass(frozen=True)
class DOESettings:
    n_initial: int
    batch_size: int
    budget: int
    q2_target: float
    min_distance: float


@dataclass(frozen=True)
class NSGA2Settings:
    pop_size: int
    n_offsprings: int
    crossover_prob: float
    crossover_eta: float
    mutation_eta: float
    mutation_prob: float
    eliminate_duplicates: bool


@dataclass(frozen=True)
class TerminationSettings:
    max_generations: int
    max_evaluations: int
    window: int
    hv_tolerance: float
    hv_reference: tuple[float, float]


@dataclass(frozen=True)
class SelectionSettings:
    rule: str
    weights: tuple[float, float]


@dataclass(frozen=True)
class SimulationSettings:
    engine: str
    moment_support: str


@dataclass(frozen=True)
class OptimiseSettings:
    """A fully resolved optimiser profile."""

    profile: str
    seed: int
    dt_s: float | str  # a step in s, or "auto" (the step follows the impactor's speed)
    output_interval_s: float
    travel_margin_mm: float
    objectives: ObjectiveSettings
    doe: DOESettings
    nsga2: NSGA2Settings
    termination: TerminationSettings
    selection: SelectionSettings
    simulation: SimulationSettings

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (TOML/JSON ready)."""
        d = asdict(self)
        # f2 came later: "ratio" (what every earlier run did) is left out, so a run made
        # before it, whose config.toml lacks it, still resumes under the same settings
        if d["objectives"]["f2"] == "ratio":
            del d["objectives"]["f2"]
        d["termination"]["hv_reference"] = list(self.termination.hv_reference)
        d["selection"]["weights"] = list(self.selection.weights)
        return d


_SECTIONS = {
    "objectives": ObjectiveSettings,
    "doe": DOESettings,
    "nsga2": NSGA2Settings,
    "termination": TerminationSettings,
    "selection": SelectionSettings,
    "simulation": SimulationSettings,
}
_SCALARS = {"seed": int, "dt_s": float, "output_interval_s": float, "travel_margin_mm": float}
MAX_SEED = 2**63 - 1  # TOML integers are signed 64-bit


def _scalar(key: str, value: Any, where: str) -> int | float | str:
    """A top-level number of a profile (or dt_s's "auto"), refused (not truncated) when of
    the wrong kind."""
    if key == "dt_s" and value == "auto":
        return value
    if key == "dt_s" and (isinstance(value, bool) or not isinstance(value, int | float)):
        raise UserError(f'{where}.{key} = {value!r}; expected a number (s) or "auto"')
    if _SCALARS[key] is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"{where}.{key} = {value!r}; expected an integer")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UserError(f"{where}.{key} = {value!r}; expected a number")
    return float(value)


# Keys added after runs were first written: a config.toml without them reads as the
# behaviour it was run with (f1 = NRMS; the rating grid was never used; f2 = the ratio).
# Every other key must be stated.
_ADDED_LATER: dict[str, tuple[str, ...]] = {"objectives": ("f1", "rating_points", "f2")}


def _typed(value: Any, kind: Any, where: str) -> Any:
    """``value`` as the declared type of its field, refused (never coerced) when of another kind.

    The dataclass annotations are the schema: int, float, bool, str, or a pair of floats.
    TOML already tells these apart, so ``"yes"`` is not a bool and ``2.5`` not an int.
    """
    if kind is bool:
        if not isinstance(value, bool):
            raise UserError(f"{where} = {value!r}; expected true or false")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"{where} = {value!r}; expected an integer")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UserError(f"{where} = {value!r}; expected a number")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise UserError(f"{where} = {value!r}; expected a text value in quotes")
        return value
    # tuple[float, float]: the only other kind a settings field has
    if not (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise UserError(f"{where} = {value!r}; expected a list of two numbers")
    return (float(value[0]), float(value[1]))


def _build(cls: type, table: dict[str, Any], where: str, optional: tuple[str, ...] = ()) -> Any:
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(table) - set(names))
    missing = [n for n in names if n not in table and n not in optional]
    if unknown:
        hints = [
            f"{u!r} (did you mean {close[0]!r}?)"
            if (close := get_close_matches(u, names, 1))
            else repr(u)
            for u in unknown
        ]
        raise UserError(f"{where}: unknown key(s) {', '.join(hints)}; expected {names}")
    if missing:
        raise UserError(f"{where}: missing key(s) {', '.join(missing)}")
    kinds = get_type_hints(cls)
    values = {
        f.name: _typed(table[f.name], kinds[f.name], f"{where}.{f.name}")
        for f in fields(cls)
        if f.name in table  # an optional key left out: the dataclass default applies
    }
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{where}: {exc}") from None


def check_settings(s: OptimiseSettings, where: str | None = None) -> None:
    """Raise one clear error for the first inconsistent value (naming ``where`` it was
    read from, the file and profile, when given)."""
    d, g, t, sel = s.doe, s.nsga2, s.termination, s.selection
    rules = [
        (0 <= s.seed <= MAX_SEED, "seed", f"an integer in [0, {MAX_SEED}]"),
        (s.dt_s == "auto" or 0 < s.dt_s <= 1e-4, "dt_s", 'a time step in (0, 1e-4] s, or "auto"'),
        (s.dt_s == "auto" or s.output_interval_s >= s.dt_s, "output_interval_s", ">= dt_s"),
        (s.output_interval_s > 0, "output_interval_s", "> 0"),
        (s.travel_margin_mm >= 0, "travel_margin_mm", ">= 0"),
        (d.n_initial >= 2, "doe.n_initial", ">= 2"),
        (d.batch_size >= 1, "doe.batch_size", ">= 1"),
        (d.budget >= d.n_initial, "doe.budget", f">= doe.n_initial ({d.n_initial})"),
        (0 < d.q2_target <= 1, "doe.q2_target", "in (0, 1]"),
        (d.min_distance >= 0, "doe.min_distance", ">= 0"),
        (g.pop_size >= 4, "nsga2.pop_size", ">= 4"),
        (g.n_offsprings >= 2, "nsga2.n_offsprings", ">= 2"),
        (0 <= g.crossover_prob <= 1, "nsga2.crossover_prob", "in [0, 1]"),
        (g.crossover_eta > 0, "nsga2.crossover_eta", "> 0"),
        (g.mutation_eta > 0, "nsga2.mutation_eta", "> 0"),
        (0 <= g.mutation_prob <= 1, "nsga2.mutation_prob", "in [0, 1] (0 means 1/n_var)"),
        (t.max_generations >= 1, "termination.max_generations", ">= 1"),
        (t.max_evaluations >= d.n_initial, "termination.max_evaluations", ">= doe.n_initial"),
        (t.window >= 1, "termination.window", ">= 1"),
        (t.hv_tolerance >= 0, "termination.hv_tolerance", ">= 0"),
        (min(t.hv_reference) > 0, "termination.hv_reference", "two positive numbers"),
        (sel.rule in ("asf", "knee"), "selection.rule", "'asf' or 'knee'"),
        (min(sel.weights) > 0, "selection.weights", "two positive numbers"),
        (
            s.simulation.engine in ("auto", "numpy", "numba"),
            "simulation.engine",
            "'auto', 'numpy' or 'numba'",
        ),
        (
            s.simulation.moment_support in ("proximal", "distal", "mean"),
            "simulation.moment_support",
            "'proximal', 'distal' or 'mean'",
        ),
    ]
    for ok, name, expected in rules:
        if not ok:
            value = _value_text(s, name)
            origin = f"{where}: " if where else ""
            raise UserError(
                f"{origin}optimiser setting {name} = {value} is invalid; expected {expected}"
            )

    if s.objectives.f1 == "iso18571":
        from pedopt import rating

        if not rating.available():
            raise UserError(
                "optimiser setting objectives.f1 = 'iso18571' needs the optional package "
                "'objective-rating-metrics' (pip install 'pedopt[rating]'); expected it "
                "installed, or f1 = 'nrms'"
            )


def _value_text(s: OptimiseSettings, name: str) -> str:
    """A setting's value as the user wrote it in TOML (numbers plain, strings quoted)."""
    value: Any = s
    for part in name.split("."):
        value = getattr(value, part)
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(f"{float(v):g}" for v in value) + "]"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int):
        return str(value)
    return f"{float(value):g}"


def settings_from_dict(table: dict[str, Any], profile: str, where: str) -> OptimiseSettings:
    """Build and check settings from one profile's table."""
    allowed = set(_SCALARS) | set(_SECTIONS)
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise UserError(
            f"{where}: unknown key(s) {', '.join(unknown)}; expected {', '.join(sorted(allowed))}"
        )
    missing = sorted(allowed - set(table))
    if missing:
        raise UserError(f"{where}: missing key(s) {', '.join(missing)}")
    kwargs: dict[str, Any] = {k: _scalar(k, table[k], where) for k in _SCALARS}
    for key, cls in _SECTIONS.items():
        if not isinstance(table[key], dict):
            raise UserError(f"{where}.{key}: expected a table")
        kwargs[key] = _build(cls, table[key], f"{where}.{key}", _ADDED_LATER.get(key, ()))
    settings = OptimiseSettings(profile=profile, **kwargs)
    check_settings(settings, where)
    return settings
