"""Synthetic specimen curves from a known design: for examples, method checks and tests.

A known design is simulated on a model and rig; its measured channel (moment or force
against deflection or time) is then turned into N "specimens": each gets a body mass
scattered about a reference, is un-scaled from the reference by equal-stress
equal-velocity scaling (so ``pedopt corridors build --reference-mass-kg`` scales it
back), and carries its own x and y scatter and digitising noise. Everything written
says it is synthetic.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pedopt.config import load_toml
from pedopt.errors import UserError
from pedopt.io import atomic_write_text
from pedopt.model.segment import load_segment
from pedopt.model.space import ParameterSpace
from pedopt.objectives import measured_channel
from pedopt.sim.rig import build_rig, load_rig_spec
from pedopt.sim.simulate import simulate
from pedopt.sim.types import OK, SimOptions

X_FACTOR = {"deflection": 1e3, "time": 1e3}  # m -> mm, s -> ms
Y_EXPONENT = {"moment": 3, "force": 2}  # EESV: moment ~ lambda^3, force ~ lambda^2


@dataclass(frozen=True)
class Scatter:
    """How the synthetic specimens differ: mass spread, per-curve x/y factors, noise."""

    n: int = 10
    reference_mass_kg: float = 75.0
    mass_cv: float = 0.10
    x_cv: float = 0.03
    y_cv: float = 0.04
    noise: float = 0.002  # of the curve's peak, per point
    points: int = 80
    seed: int = 0


def _standardised(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    z = rng.standard_normal(shape)
    return (z - z.mean(axis=1, keepdims=True)) / z.std(axis=1, ddof=1, keepdims=True)


def _known_result(
    model_file: str | os.PathLike,
    rig_file: str | os.PathLike,
    design: str | os.PathLike | dict[str, float],
    *,
    travel_m: float,
    location: str = "",
) -> Any:
    """The known design (a TOML file of variables, or the mapping) simulated on the rig."""
    model = load_segment(Path(model_file).stem, model_file)
    space = ParameterSpace(model, None)
    variables: dict[str, Any] = design if isinstance(design, dict) else load_toml(design)
    design_file = "the design" if isinstance(design, dict) else design
    missing = [n for n in space.names if n not in variables]
    if missing:
        raise UserError(f"{design_file}: lacks {', '.join(missing)}")
    x = np.array([[float(variables[n]) for n in space.names]])
    rig = build_rig(model, load_rig_spec(rig_file), configuration="known", location=location)
    res = simulate(rig, space.decode(x), SimOptions(travel=travel_m, output_interval=1e-4))
    if res.status[0] != OK:
        raise RuntimeError(f"the known design did not run ({res.status_names()[0]})")
    return res


def known_curve(
    model_file: str | os.PathLike,
    rig_file: str | os.PathLike,
    design_file: str | os.PathLike | dict[str, float],
    *,
    travel_m: float,
    quantity: str,
    abscissa: str,
    cfc: float = 0.0,
    location: str = "",
) -> tuple[np.ndarray, np.ndarray]:
    """The known design's measured channel: x (mm or ms) and y (Nm or N)."""
    res = _known_result(model_file, rig_file, design_file, travel_m=travel_m, location=location)
    xs, ys = measured_channel(res, quantity, abscissa, cfc)
    ok = np.isfinite(ys[0]) & np.isfinite(xs)
    return xs[ok] * X_FACTOR[abscissa], ys[0][ok]


def write_specimens(
    out_dir: str | os.PathLike,
    x: np.ndarray,
    y: np.ndarray,
    scatter: Scatter,
    *,
    quantity: str,
    decimal_comma: bool = False,
) -> list[Path]:
    """Write ``scatter.n`` specimen CSVs and ``metadata.csv``; return the curve files."""
    rng = np.random.default_rng(scatter.seed)
    # standardised draws (sample mean 0, SD 1): the specimens' scatter is centred on the
    # known design, so a corridor average can recover it up to the averaging itself
    z = _standardised(rng, (3, scatter.n))
    out = Path(out_dir)
    sep, fmt = (";", lambda v: f"{v:.6g}".replace(".", ",")) if decimal_comma else (",", str)
    peak = float(np.max(np.abs(y)))
    rows = [f"specimen{sep}mass_kg{sep}length_mm{sep}sex{sep}age{sep}exclude"]
    files = []
    for i in range(scatter.n):
        mass = scatter.reference_mass_kg * max(0.6, 1 + scatter.mass_cv * z[0, i])
        lam = (scatter.reference_mass_kg / mass) ** (1 / 3)
        fx = 1 + scatter.x_cv * z[1, i]
        fy = 1 + scatter.y_cv * z[2, i]
        grid = np.linspace(x[0], x[-1], scatter.points)
        yy = np.interp(grid, x, y) * fy + scatter.noise * peak * rng.standard_normal(grid.size)
        sx = grid * fx / lam
        sy = yy / lam ** Y_EXPONENT[quantity]
        name = f"SYN{i + 1:02d}"
        lines = ["x,y" if not decimal_comma else "x;y"]
        lines += [f"{fmt(a)}{sep}{fmt(b)}" for a, b in zip(sx, sy, strict=True)]
        path = out / f"{name}.csv"
        atomic_write_text(path, "\n".join(lines) + "\n")
        files.append(path)
        sex = "M" if i % 2 == 0 else "F"
        rows.append(f"{name}{sep}{fmt(round(mass, 3))}{sep}{sep}{sex}{sep}{50 + i}{sep}no")
    atomic_write_text(out / "metadata.csv", "\n".join(rows) + "\n")
    atomic_write_text(
        out / "SYNTHETIC.md",
        "SYNTHETIC specimen curves, generated by pedopt.synthetic from a known design "
        "(see the example's known_design.toml); not measured data.\n",
    )
    return files


@dataclass(frozen=True)
class RawChannels:
    """How synthetic raw test channels differ from a clean curve (all assumptions).

    A record starts ``pre_contact_ms`` before contact (scattered by ``pre_contact_cv``)
    while the impactor approaches at its first speed, carries a load-cell offset drawn
    from ``offset_N`` (the 130-250 N pre-contact artefact a real femur series had;
    issue 22) plus ``noise_N`` of white noise, fractures at a fraction of the curve's
    travel drawn from ``fracture_at``, falls with time constant ``drop_ms`` after it, and
    runs on ``post_ms`` past fracture, sampled every ``sample_ms``.
    """

    pre_contact_ms: float = 3.0
    pre_contact_cv: float = 0.3
    offset_N: tuple[float, float] = (130.0, 250.0)
    noise_N: float = 6.0
    fracture_at: tuple[float, float] = (0.80, 0.92)
    drop_ms: float = 0.25
    post_ms: float = 3.0
    sample_ms: float = 0.05


def known_channels(
    model_file: str | os.PathLike,
    rig_file: str | os.PathLike,
    design_file: str | os.PathLike,
    *,
    travel_m: float,
    quantity: str,
    cfc: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The known design's time (ms), impactor displacement (mm) and channel (N or Nm)."""
    res = _known_result(model_file, rig_file, design_file, travel_m=travel_m)
    t, y = measured_channel(res, quantity, "time", cfc)
    d, _ = measured_channel(res, quantity, "deflection", cfc)
    ok = np.isfinite(y[0]) & np.isfinite(d)
    return t[ok] * X_FACTOR["time"], d[ok] * X_FACTOR["deflection"], y[0][ok]


def write_raw_channels(  # noqa: PLR0913 - one keyword per property of the raw record
    out_dir: str | os.PathLike,
    t_ms: np.ndarray,
    d_mm: np.ndarray,
    y: np.ndarray,
    scatter: Scatter,
    raw: RawChannels,
    *,
    quantity: str,
) -> tuple[list[Path], dict[str, dict[str, float]]]:
    """Write raw ``time_ms,displacement_mm,<channel>`` records and ``metadata.csv``.

    Each specimen is the known channel un-scaled to its own mass (as
    :func:`write_specimens`), then recorded as a test rig would: before contact, after
    fracture, with an offset and noise. Returns the files and, per specimen, the truth
    (contact time and displacement, offset, fracture time) a check can compare with.
    """
    rng = np.random.default_rng(scatter.seed)
    z = _standardised(rng, (3, scatter.n))
    out = Path(out_dir)
    column = "force_N" if quantity == "force" else "moment_Nm"
    v0 = float((d_mm[1] - d_mm[0]) / (t_ms[1] - t_ms[0]))  # mm/ms = m/s
    rows = ["specimen,mass_kg,length_mm,sex,age,exclude"]
    files, truth = [], {}
    for i in range(scatter.n):
        mass = scatter.reference_mass_kg * max(0.6, 1 + scatter.mass_cv * z[0, i])
        lam = (scatter.reference_mass_kg / mass) ** (1 / 3)
        fx = (1 + scatter.x_cv * z[1, i]) / lam  # time and displacement alike (equal velocity)
        fy = (1 + scatter.y_cv * z[2, i]) / lam ** Y_EXPONENT[quantity]
        pre = raw.pre_contact_ms * (1 + raw.pre_contact_cv * rng.uniform(-1, 1))
        offset = rng.uniform(*raw.offset_N)
        frac = rng.uniform(*raw.fracture_at)
        t_frac = float(np.interp(frac * d_mm[-1], d_mm, t_ms)) * fx
        tt = np.arange(0.0, pre + t_frac + raw.post_ms, raw.sample_ms)
        since = tt - pre  # time since contact
        curve_t = np.clip(since, 0.0, t_frac) / fx
        disp = (
            np.where(
                since < 0,
                v0 * since,
                np.interp(curve_t, t_ms, d_mm) * fx
                + v0 * np.clip(since - t_frac, 0.0, None) * 0.8,  # slows on after the break
            )
            + v0 * pre
        )  # the displacement channel reads 0 at the start of the record
        load = np.interp(curve_t, t_ms, y) * fy
        load = np.where(since < 0, 0.0, load)
        load = np.where(since > t_frac, load * np.exp(-(since - t_frac) / raw.drop_ms), load)
        signal = load + offset + raw.noise_N * rng.standard_normal(tt.size)
        name = f"RAW{i + 1:02d}"
        lines = [f"time_ms,displacement_mm,{column}"]
        lines += [f"{a:.4f},{b:.5f},{c:.3f}" for a, b, c in zip(tt, disp, signal, strict=True)]
        path = out / f"{name}.csv"
        atomic_write_text(path, "\n".join(lines) + "\n")
        files.append(path)
        truth[name] = {
            "contact_ms": pre,
            "contact_mm": v0 * pre,
            "offset": offset,
            "fracture_ms": pre + t_frac,
            "peak": float(np.max(load)),
        }
        sex = "M" if i % 2 == 0 else "F"
        rows.append(f"{name},{round(mass, 3)},,{sex},{50 + i},no")
    atomic_write_text(out / "metadata.csv", "\n".join(rows) + "\n")
    atomic_write_text(
        out / "SYNTHETIC.md",
        "SYNTHETIC raw test channels, generated by pedopt.synthetic.write_raw_channels from "
        "a known design: a record before contact with a load-cell offset and noise, the "
        "loading, a fracture and the record after it. Not measured data.\n",
    )
    return files, truth


# --------------------------------------------------------------------------- a population


@dataclass(frozen=True)
class Population:
    """How a synthetic population's specimens differ (every number an assumption).

    Each specimen's mass is drawn about ``reference_mass_kg`` (CV ``mass_cv``); its own
    design, in the reference subject's units, is the population's mean design with every
    variable multiplied by ``1 + design_cv z`` (z standard normal, kept inside the bounds),
    then scaled to the specimen (moments x lambda^3, damping x lambda^4, angles kept). Its
    curve is simulated on the model scaled to its mass, with white noise of ``noise`` x the
    peak per point.
    """

    n: int = 8
    reference_mass_kg: float = 0.68
    mass_cv: float = 0.12
    design_cv: float = 0.10
    noise: float = 0.005
    points: int = 100
    seed: int = 0


def population_designs(
    space: ParameterSpace, mean: dict[str, float], population: Population
) -> tuple[np.ndarray, np.ndarray]:
    """(masses (n,), designs in reference units (n, n_var)) drawn about ``mean``."""
    rng = np.random.default_rng([population.seed, 23])
    z_mass = _standardised(rng, (1, population.n))[0]
    masses = population.reference_mass_kg * np.maximum(0.6, 1 + population.mass_cv * z_mass)
    x_mean = np.array([float(mean[n]) for n in space.names])
    z = rng.standard_normal((population.n, space.n_var))
    designs = np.clip(x_mean * (1 + population.design_cv * z), space.lower, space.upper)
    return masses, designs


def _with_stiffness(design: dict[str, float]) -> dict[str, float]:
    """``design`` plus each restraint segment's slope ``{r}_stiffness_k = moment_k / angle_k``
    (Nm/rad): the variables of a study that bounds restraints as stiffness."""
    out = dict(design)
    for name, value in design.items():
        if "_moment_" in name:
            angle = design[name.replace("_moment_", "_angle_")]
            out[name.replace("_moment_", "_stiffness_")] = value / angle
    return out


def write_population(  # noqa: PLR0913 - one keyword per input of the synthetic population
    out_dir: str | os.PathLike,
    model_file: str | os.PathLike,
    rigs: dict[str, str | os.PathLike],
    mean_design: str | os.PathLike,
    population: Population,
    *,
    travel_m: float,
    quantity: str,
    cfc: float = 180.0,
) -> pd.DataFrame:
    """Write a synthetic population's curves and ``metadata.csv``; return the truth table.

    ``rigs`` maps configuration names to rig files: one configuration writes its curves into
    ``out_dir``, several into ``out_dir/<configuration>/``. The truth (one row per specimen:
    mass, lambda, every variable in the specimen's units and ``_ref`` in the reference's) is
    returned for the caller to keep outside the specimen folder (a CSV there would be read
    as a curve).
    """
    from pedopt.model.scaling import scale_model
    from pedopt.similitude import unit_exponent

    model = load_segment(Path(model_file).stem, model_file)
    space = ParameterSpace(model, None)
    masses, designs = population_designs(space, load_toml(mean_design), population)
    out = Path(out_dir)
    folders = {n: out if len(rigs) == 1 else out / n for n in rigs}
    rows, truth = ["specimen,mass_kg,length_mm,sex,age,exclude"], []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (mass, x_ref) in enumerate(zip(masses, designs, strict=True)):
            sid = f"SYNP{i + 1:02d}"
            scaled = Path(tmp) / f"{sid}.toml"
            scale = scale_model(
                model_file,
                scaled,
                mass_kg=round(float(mass), 4),
                reference_mass_kg=population.reference_mass_kg,
                subject={"id": sid, "synthetic": "yes"},
            )
            k = np.array([unit_exponent(space.units(n)) for n in space.names])
            x = x_ref * scale.length**k
            design = dict(zip(space.names, x.tolist(), strict=True))
            for name, rig in rigs.items():
                cx, cy = known_curve(
                    scaled,
                    rig,
                    design,
                    travel_m=travel_m * scale.length,
                    quantity=quantity,
                    abscissa="deflection",
                    cfc=cfc,
                )
                grid = np.linspace(cx[0], cx[-1], population.points)
                peak = float(np.max(np.abs(cy)))
                # one stream per specimen and configuration: a curve's noise does not depend
                # on which other configurations are made with it
                rng = np.random.default_rng([population.seed, 29, i, list(rigs).index(name)])
                yy = np.interp(grid, cx, cy) + population.noise * peak * rng.standard_normal(
                    grid.size
                )
                lines = ["x,y", *(f"{a:.6g},{b:.6g}" for a, b in zip(grid, yy, strict=True))]
                atomic_write_text(folders[name] / f"{sid}.csv", "\n".join(lines) + "\n")
            rows.append(f"{sid},{round(float(mass), 4)},,{'MF'[i % 2]},{50 + i},no")
            ref = dict(zip(space.names, x_ref.tolist(), strict=True))
            truth.append(
                {"specimen": sid, "mass_kg": round(float(mass), 4), "length_factor": scale.length}
                | _with_stiffness(design)
                | {f"{n}_ref": v for n, v in _with_stiffness(ref).items()}
            )
    for folder in folders.values():
        atomic_write_text(folder / "metadata.csv", "\n".join(rows) + "\n")
        atomic_write_text(
            folder / "SYNTHETIC.md",
            "SYNTHETIC specimen curves of a synthetic population (pedopt.synthetic."
            "write_population): each specimen's own known design, drawn about a known mean, "
            "simulated on the model scaled to its mass, with known noise. Not measured data.\n",
        )
    return pd.DataFrame(truth)
