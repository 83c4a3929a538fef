"""Injury criteria of a calibrated design: restraint moments at 50% fracture risk.

After the seed paper's "Injury Criteria Determination": each configuration is simulated
until the segment moment (support reaction times dynamic arm) reaches the 50%-risk
fracture moment of that configuration's risk curve; the moment then carried by the Cardan
restraint closest to the impact (proximal third -> prox, mid span -> mid, distal third ->
distal) is the injury criterion of that restraint.

Risk curves (Weibull or logistic, per configuration) are read from ``risk_curves.toml``
beside the run's corridors. The paper's own curves (Kerrigan et al. 2004, Ivarsson et al.
2005) are not available, so the shipped curves are stated assumptions whose 50% point is
each corridor sidecar's ``risk50_moment_Nm``.

"""

from __future__ import annotations

import json
import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pedopt.errors import UserError
from pedopt.io import atomic_write_csv, atomic_write_json
from pedopt.rundir import INJURY, SELECTED, RunData, open_run
from pedopt.sim.rig import Rig
from pedopt.sim.simulate import simulate
from pedopt.sim.types import DIVERGED, STOPPED, SimOptions, SimulationResult
from pedopt.vocab import RESTRAINT_AT_LOCATION

RISK_CURVES_FILE = "risk_curves.toml"
INJURY_CSV = INJURY
DEFAULT_TRAVEL_FACTOR = 1.5
"""Injury runs go this many times the corridor's last deflection: past the corridor's
end, because a design may reach the 50%-risk moment only after it (the rig itself stops
nothing; the skin's last point is at 60 mm)."""

DEFAULT_WEIBULL_SHAPE = 6.0
RISK_MODELS = ("weibull", "logistic")
RISK_PROVENANCES = ("published", "assumption")
_RISK_KEYS = {
    "weibull": ({"model", "shape", "provenance", "source"}, {"scale_Nm", "median_Nm"}),
    "logistic": ({"model", "median_Nm", "width_Nm", "provenance", "source"}, set()),
}

PAPER_INJURY_MOMENTS_NM: dict[str, float] = {
    "leg_proximal_third": 131.0,
    "leg_mid_span": 344.0,
    "leg_distal_third": 177.0,
    "thigh_mid_span": 492.0,
    "thigh_distal_third": 280.0,
}
"""The seed paper's injury criteria (restraint moment at 50% risk), Results section."""

PAPER_SOURCE = (
    "Kerrigan et al., A new detailed multi-body model of the pedestrian lower extremity, "
    "Results: 131, 344, 177 Nm (proximal, mid, distal leg restraints); 492, 280 Nm (mid, "
    "distal thigh restraints); from the published corridors and risk curves"
)
CRITERION = (
    "moment of the Cardan restraint closest to the impact at the instant the segment "
    "moment first reaches the 50%-risk fracture moment (linear damping, as in the bending "
    "calibration)"
)

REACHED, NOT_REACHED, DIVERGED_NAME = "reached", "not_reached", "diverged"
COLUMNS = (
    "eval",
    "selected",
    "configuration",
    "location",
    "restraint",
    "risk50_segment_moment_Nm",
    "injury_moment_Nm",
    "elastic_moment_Nm",
    "damping_moment_Nm",
    "time_ms",
    "deflection_mm",
    "status",
    "paper_injury_moment_Nm",
    "travel_mm",
    "ram_to_joint_mm",
    "risk_curve",
)


# --------------------------------------------------------------------------- risk curves


def _check_probability(p: Any) -> np.ndarray:
    arr = np.asarray(p, dtype=float)
    bad = ~((arr > 0.0) & (arr < 1.0))
    if bad.any():
        value = float(arr.reshape(-1)[np.flatnonzero(bad.reshape(-1))[0]])
        raise UserError(f"risk p = {value!r}; expected a probability strictly between 0 and 1")
    return arr


def _check_moment(moment: Any) -> np.ndarray:
    arr = np.asarray(moment, dtype=float)
    bad = ~(np.isfinite(arr) & (arr >= 0.0))
    if bad.any():
        value = float(arr.reshape(-1)[np.flatnonzero(bad.reshape(-1))[0]])
        raise UserError(f"bending moment M = {value!r}; expected a finite moment magnitude >= 0 Nm")
    return arr


@dataclass(frozen=True)
class RiskCurve:
    """Fracture risk as a function of the segment bending moment, for one configuration.

    ``weibull``: ``P = 1 - exp(-(M / scale_Nm) ** shape)``.
    ``logistic``: ``P = 1 / (1 + exp(-(M - median_Nm) / width_Nm))``.
    """

    configuration: str
    model: str
    provenance: str
    source: str
    shape: float = math.nan  # Weibull k
    scale_Nm: float = math.nan  # Weibull lambda
    median_Nm: float = math.nan  # logistic M50 (for Weibull derived from scale and shape)
    width_Nm: float = math.nan  # logistic s

    def __post_init__(self) -> None:
        where = f"risk curve {self.configuration}"
        if self.model not in RISK_MODELS:
            raise UserError(f"{where}: model = {self.model!r}; expected one of {RISK_MODELS}")
        if self.provenance not in RISK_PROVENANCES:
            raise UserError(
                f"{where}: provenance = {self.provenance!r}; expected one of {RISK_PROVENANCES}"
            )
        if self.model == "weibull":
            for name in ("shape", "scale_Nm"):
                value = getattr(self, name)
                if not (math.isfinite(value) and value > 0):
                    raise UserError(f"{where}: {name} = {value!r}; expected a number > 0")
            object.__setattr__(
                self, "median_Nm", self.scale_Nm * math.log(2.0) ** (1.0 / self.shape)
            )
        else:
            if not (math.isfinite(self.median_Nm) and self.median_Nm > 0):
                raise UserError(
                    f"{where}: median_Nm = {self.median_Nm!r}; expected a moment > 0 Nm"
                )
            if not (math.isfinite(self.width_Nm) and self.width_Nm > 0):
                raise UserError(f"{where}: width_Nm = {self.width_Nm!r}; expected a width > 0 Nm")

    @classmethod
    def weibull_from_median(
        cls,
        configuration: str,
        median_Nm: float,
        shape: float = DEFAULT_WEIBULL_SHAPE,
        *,
        provenance: str = "assumption",
        source: str = "",
    ) -> RiskCurve:
        """The Weibull curve with 50% risk at ``median_Nm``: lambda = M50 / ln(2)^(1/k)."""
        if not (math.isfinite(shape) and shape > 0):
            raise UserError(f"risk curve {configuration}: shape = {shape!r}; expected > 0")
        if not (math.isfinite(median_Nm) and median_Nm > 0):
            raise UserError(
                f"risk curve {configuration}: median_Nm = {median_Nm!r}; expected a moment > 0 Nm"
            )
        scale = median_Nm / math.log(2.0) ** (1.0 / shape)
        return cls(configuration, "weibull", provenance, source, shape=shape, scale_Nm=scale)

    def risk(self, moment_Nm: Any) -> np.ndarray | float:
        """Probability of fracture at segment moment(s) ``moment_Nm`` (>= 0 Nm)."""
        m = _check_moment(moment_Nm)
        if self.model == "weibull":
            p = -np.expm1(-((m / self.scale_Nm) ** self.shape))
        else:
            p = 1.0 / (1.0 + np.exp(-(m - self.median_Nm) / self.width_Nm))
        return float(p) if p.ndim == 0 else p

    def moment_at_risk(self, p: Any) -> np.ndarray | float:
        """Inverse of :meth:`risk`: the segment moment (Nm) at fracture probability ``p``."""
        p = _check_probability(p)
        if self.model == "weibull":
            m = self.scale_Nm * (-np.log1p(-p)) ** (1.0 / self.shape)
        else:
            m = self.median_Nm + self.width_Nm * np.log(p / (1.0 - p))
            if np.any(m < 0):
                raise UserError(
                    f"risk curve {self.configuration}: risk {p!r} lies below the curve's "
                    "risk at M = 0; expected a higher probability"
                )
        return float(m) if m.ndim == 0 else m

    def describe(self) -> str:
        """One-line summary, e.g. 'weibull k=6 lambda=308.6 Nm (M50 291 Nm, assumption)'."""
        if self.model == "weibull":
            body = f"weibull k={self.shape:g} lambda={self.scale_Nm:.4g} Nm"
        else:
            body = f"logistic M50={self.median_Nm:.4g} Nm s={self.width_Nm:.4g} Nm"
        return f"{body} (M50 {self.median_Nm:.4g} Nm, {self.provenance})"

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"model": self.model}
        if self.model == "weibull":
            out |= {"shape": self.shape, "scale_Nm": self.scale_Nm}
        else:
            out |= {"width_Nm": self.width_Nm}
        out |= {"median_Nm": self.median_Nm, "provenance": self.provenance, "source": self.source}
        return out


def default_risk_curve(corridor: Any) -> RiskCurve:
    """The built-in assumption: Weibull, k = 6, 50% risk at the sidecar's risk50 moment."""
    return RiskCurve.weibull_from_median(
        corridor.name,
        corridor.risk50_moment_Nm,
        DEFAULT_WEIBULL_SHAPE,
        source=(
            f"built-in assumption: Weibull with shape k = {DEFAULT_WEIBULL_SHAPE:g} and its "
            "50% point at the corridor sidecar's risk50_moment_Nm (no risk_curves.toml found)"
        ),
    )


def _number(value: Any, where: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UserError(f"{where}: {key} = {value!r}; expected a number")
    return float(value)


def load_risk_curves(
    corridors: dict[str, Any], path: str | os.PathLike | None = None
) -> tuple[dict[str, RiskCurve], str]:
    """Risk curves of ``corridors`` (name -> Corridor) and where they came from.

    ``path`` defaults to ``risk_curves.toml`` in the corridors' folder; without that file
    the built-in assumption (:func:`default_risk_curve`) serves every configuration.
    """
    if path is None:
        first = next(iter(corridors.values()))
        folder = first.source_path.parent if first.source_path is not None else None
        candidate = folder / RISK_CURVES_FILE if folder is not None else None
        if candidate is None or not candidate.is_file():
            return {n: default_risk_curve(c) for n, c in corridors.items()}, "built-in default"
        path = candidate
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: risk-curve file not found")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: invalid TOML: {exc}") from None
    curves: dict[str, RiskCurve] = {}
    for name, corridor in corridors.items():
        where = f"{path}, table [{name}]"
        table = data.get(name)
        if not isinstance(table, dict):
            raise UserError(f"{path}: no risk curve for {name}; expected a [{name}] table")
        model = table.get("model")
        if model not in RISK_MODELS:
            raise UserError(f"{where}: model = {model!r}; expected one of {RISK_MODELS}")
        required, choice = _RISK_KEYS[model]
        missing = sorted(required - set(table))
        unknown = sorted(set(table) - required - choice)
        if missing:
            raise UserError(f"{where}: missing key(s) {', '.join(missing)}")
        if unknown:
            raise UserError(
                f"{where}: unknown key(s) {', '.join(unknown)}; expected "
                f"{', '.join(sorted(required | choice))}"
            )
        if model == "weibull" and len(choice & set(table)) != 1:
            raise UserError(f"{where}: expected exactly one of scale_Nm or median_Nm")
        median = table.get("median_Nm")
        if median == "corridor":
            median = corridor.risk50_moment_Nm
        elif median is not None:
            median = _number(median, where, "median_Nm")
        common = {"provenance": table["provenance"], "source": str(table["source"])}
        if model == "weibull":
            shape = _number(table["shape"], where, "shape")
            if "scale_Nm" in table:
                curve = RiskCurve(
                    name,
                    "weibull",
                    shape=shape,
                    scale_Nm=_number(table["scale_Nm"], where, "scale_Nm"),
                    **common,
                )
            else:
                curve = RiskCurve.weibull_from_median(name, median, shape, **common)
        else:
            curve = RiskCurve(
                name,
                "logistic",
                median_Nm=median,
                width_Nm=_number(table["width_Nm"], where, "width_Nm"),
                **common,
            )
        curves[name] = curve
    return curves, str(path)


# --------------------------------------------------------------------------- injury runs


@dataclass
class InjuryResult:
    """Injury table plus what produced it (histories kept for checks and plots)."""

    frame: pd.DataFrame
    results: dict[str, SimulationResult]
    curves: dict[str, RiskCurve]
    curve_source: str
    travel_factor: float
    evals: list[int]


def injury_options(
    run: RunData,
    curves: dict[str, RiskCurve],
    *,
    travel_factor: float = DEFAULT_TRAVEL_FACTOR,
    output_interval: float | None = None,
) -> dict[str, SimOptions]:
    """Per-configuration options of the stop-at-50%-risk runs."""
    if not (math.isfinite(travel_factor) and travel_factor > 0):
        raise UserError(
            f"travel_factor = {travel_factor!r}; expected a positive multiple of the "
            "corridor's last deflection"
        )
    out = {}
    for name, corridor in run.study.corridors.items():
        changes: dict[str, Any] = {
            "travel": travel_factor * corridor.max_deflection_m,
            "stop_moment": float(curves[name].moment_at_risk(0.5)),
        }
        if output_interval is not None:
            changes["output_interval"] = output_interval
        out[name] = run.sim_options(name, **changes)
    return out


def criterion_restraint(rig: Rig, location: str) -> str:
    """The restraint whose moment is the configuration's injury criterion.

    The paper's rule for its three ram locations ("distal restraint for distal bending");
    for any other set-up, the restraint whose joint lies nearest the loading centre.
    """
    named = RESTRAINT_AT_LOCATION.get(location)
    if named in rig.restraint_names:
        return named
    nearest = int(np.argmin(np.abs(rig.joint[:, 0] - rig.ram_u)))
    return rig.restraint_names[nearest]


def compute_injury(
    run: RunData,
    design: str | int = "selected",
    *,
    travel_factor: float = DEFAULT_TRAVEL_FACTOR,
    output_interval: float | None = None,
    risk_curves: str | os.PathLike | None = None,
    target_scale: float = 1.0,
) -> InjuryResult:
    """Simulate the design(s) to the 50%-risk moment: one batched call per configuration.

    ``target_scale`` moves every 50 %-risk target by that factor (a sensitivity check:
    how much the criteria depend on where the target falls on the curve).
    """
    rows, X = run.designs(design)
    curves, curve_source = load_risk_curves(run.study.corridors, risk_curves)
    if target_scale != 1.0:
        if not (math.isfinite(target_scale) and target_scale > 0):
            raise UserError(f"target scale {target_scale:g}; expected a positive factor")
        curves = {
            n: RiskCurve.weibull_from_median(
                n,
                c.moment_at_risk(0.5) * target_scale,
                c.shape if c.model == "weibull" else DEFAULT_WEIBULL_SHAPE,
                provenance=c.provenance,
                source=f"{c.source} (50 % point x {target_scale:g})",
            )
            for n, c in curves.items()
        }
        curve_source = f"{curve_source}, 50 % points x {target_scale:g}"
    options = injury_options(
        run, curves, travel_factor=travel_factor, output_interval=output_interval
    )
    chars = run.study.space.decode(X, check_bounds=False)
    evals = [int(e) for e in rows["eval"]]
    chosen = run.selected_eval
    records = []
    results = {}
    for name, corridor in run.study.corridors.items():
        res = simulate(run.study.rigs[name], chars, options[name])
        results[name] = res
        rig = run.study.rigs[name]
        restraint = criterion_restraint(rig, corridor.location)
        k = run.study.space.restraints.index(restraint)
        for i, ev in enumerate(evals):
            status = int(res.status[i])
            total = float(res.stop["restraint_total"][i, k])
            elastic = float(res.stop["restraint_elastic"][i, k])
            reached = status == STOPPED and math.isfinite(total)
            # The LM ram bends every joint the same (negative) way in rig coordinates; the
            # criteria are magnitudes, so turn the values by the sign of the total torque.
            sign = math.copysign(1.0, total) if reached and total != 0 else 1.0
            records.append(
                {
                    "eval": ev,
                    "selected": chosen is not None and ev == chosen,
                    "configuration": name,
                    "location": corridor.location,
                    "restraint": restraint,
                    "risk50_segment_moment_Nm": options[name].stop_moment,
                    "injury_moment_Nm": sign * total if reached else math.nan,
                    "elastic_moment_Nm": sign * elastic if reached else math.nan,
                    "damping_moment_Nm": sign * (total - elastic) if reached else math.nan,
                    "time_ms": float(res.stop["time"][i]) * 1e3 if reached else math.nan,
                    "deflection_mm": (
                        float(res.stop["deflection"][i]) * 1e3 if reached else math.nan
                    ),
                    "status": (
                        REACHED if reached else DIVERGED_NAME if status == DIVERGED else NOT_REACHED
                    ),
                    "paper_injury_moment_Nm": PAPER_INJURY_MOMENTS_NM.get(name, math.nan),
                    "travel_mm": options[name].travel * 1e3,
                    "ram_to_joint_mm": abs(rig.ram_u - float(rig.joint[k, 0])) * 1e3,
                    "risk_curve": curves[name].describe(),
                }
            )
    frame = pd.DataFrame.from_records(records, columns=list(COLUMNS))
    return InjuryResult(frame, results, curves, curve_source, travel_factor, evals)


def _json_number(value: Any) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def injury_block(result: InjuryResult, eval_id: int) -> dict[str, Any]:
    """The ``injury`` entry of ``selected.json`` for one design (NaN written as null)."""
    rows = result.frame[result.frame["eval"] == eval_id]
    per_config = {}
    for _, r in rows.iterrows():
        per_config[r["configuration"]] = {
            "restraint": r["restraint"],
            "status": r["status"],
            "risk50_segment_moment_Nm": _json_number(r["risk50_segment_moment_Nm"]),
            "injury_moment_Nm": _json_number(r["injury_moment_Nm"]),
            "elastic_moment_Nm": _json_number(r["elastic_moment_Nm"]),
            "damping_moment_Nm": _json_number(r["damping_moment_Nm"]),
            "time_ms": _json_number(r["time_ms"]),
            "deflection_mm": _json_number(r["deflection_mm"]),
            "paper_injury_moment_Nm": _json_number(r["paper_injury_moment_Nm"]),
            "risk_curve": result.curves[r["configuration"]].to_dict(),
        }
    block: dict[str, Any] = {
        "criterion": CRITERION,
        "eval": int(eval_id),
        "travel_factor": result.travel_factor,
        "risk_curve_source": result.curve_source,
    }
    if any(name in PAPER_INJURY_MOMENTS_NM for name in per_config):
        block["paper_source"] = PAPER_SOURCE  # only where the paper has values to compare
    block["per_configuration"] = per_config
    return block


def injury_moments(
    run_dir: str | os.PathLike,
    design: str | int = "selected",
    *,
    travel_factor: float = DEFAULT_TRAVEL_FACTOR,
    output_interval: float | None = None,
    risk_curves: str | os.PathLike | None = None,
    corridor_dir: str | os.PathLike | None = None,
    write: bool = True,
) -> pd.DataFrame:
    """Injury moments of a run's design(s), one row per design and configuration.

    ``design``: 'selected' (``selected.json``), 'all' (every ``pareto.csv`` design) or an
    eval id of ``evaluations.csv``. With ``write``, the table goes to ``RUN_DIR/injury.csv``
    and, when the selected design is among those computed, an ``injury`` block into
    ``selected.json`` (other keys kept). A design that never reaches the 50%-risk moment
    within ``travel_factor`` x the corridor's last deflection is ``not_reached`` (NaN
    moments), one that diverges ``diverged``.
    """
    run = open_run(run_dir, corridor_dir=corridor_dir)
    result = compute_injury(
        run,
        design,
        travel_factor=travel_factor,
        output_interval=output_interval,
        risk_curves=risk_curves,
    )
    if write:
        write_injury(run, result)
    return result.frame


def write_injury(run: RunData, result: InjuryResult) -> None:
    """Write ``injury.csv`` and, for the selected design, the ``selected.json`` block.

    Rows of designs computed earlier (another ``--design``) are kept; the designs just
    computed replace their old rows, so the file gathers every design asked for.
    """
    frame = result.frame
    path = run.dir / INJURY_CSV
    if path.is_file():
        old = pd.read_csv(path)
        if list(old.columns) == list(COLUMNS):
            keep = old[~old["eval"].isin(result.evals)]
            if len(keep):
                frame = pd.concat([keep, frame], ignore_index=True)
                frame = frame.sort_values(["eval", "configuration"], kind="stable")
    atomic_write_csv(path, frame)
    chosen = run.selected_eval
    if chosen is not None and chosen in result.evals:
        # Re-read so keys written by others since open_run survive the rewrite.
        path = run.dir / SELECTED
        selected = json.loads(path.read_text())
        selected["injury"] = injury_block(result, chosen)
        atomic_write_json(path, selected)
        run.selected = selected


def read_injury(run: RunData, eval_id: int) -> pd.DataFrame | None:
    """Cached injury rows of one design (``injury.csv``), or None when absent/incomplete."""
    path = run.dir / INJURY_CSV
    if not path.is_file():
        return None
    frame = pd.read_csv(path)
    if "eval" not in frame.columns:
        return None
    rows = frame[frame["eval"] == eval_id]
    if set(rows["configuration"]) != set(run.study.corridors):
        return None
    return rows.reset_index(drop=True)


# --------------------------------------------------------------------------- text


def _fmt(value: Any, spec: str = ".1f") -> str:
    value = float(value)
    return format(value, spec) if math.isfinite(value) else "-"


def format_table(frame: pd.DataFrame) -> str:
    """The injury table as aligned text with the paper's values beside."""
    header = (
        f"{'eval':>5}  {'configuration':<20} {'restraint':<9} {'M50 seg':>8} {'restraint':>9} "
        f"{'elastic':>8} {'t':>6} {'defl':>6} {'paper':>6}  status"
    )
    units = (
        f"{'':>5}  {'':<20} {'':<9} {'(Nm)':>8} {'(Nm)':>9} {'(Nm)':>8} {'(ms)':>6} "
        f"{'(mm)':>6} {'(Nm)':>6}"
    )
    lines = [header, units]
    for _, r in frame.iterrows():
        mark = "*" if bool(r["selected"]) else " "
        lines.append(
            f"{int(r['eval']):>4}{mark}  {r['configuration']:<20} {r['restraint']:<9} "
            f"{_fmt(r['risk50_segment_moment_Nm']):>8} {_fmt(r['injury_moment_Nm']):>9} "
            f"{_fmt(r['elastic_moment_Nm']):>8} {_fmt(r['time_ms'], '.2f'):>6} "
            f"{_fmt(r['deflection_mm']):>6} {_fmt(r['paper_injury_moment_Nm'], '.0f'):>6}  "
            f"{r['status']}"
        )
    return "\n".join(lines)


__all__ = [
    "COLUMNS",
    "DEFAULT_TRAVEL_FACTOR",
    "InjuryResult",
    "PAPER_INJURY_MOMENTS_NM",
    "RiskCurve",
    "compute_injury",
    "criterion_restraint",
    "default_risk_curve",
    "format_table",
    "injury_block",
    "injury_moments",
    "injury_options",
    "load_risk_curves",
    "read_injury",
    "write_injury",
]
