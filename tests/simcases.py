"""Model and rig files for simulator tests: the shipped ones, and made-up rigs of other kinds.

Builders return plain dicts in the file formats, so a test can change one field and
write the file; :func:`load` writes and reads them back through pedopt's own readers.
"""

from __future__ import annotations

import copy
import tomllib
from functools import cache
from pathlib import Path

import numpy as np
import tomli_w

from pedopt.model import ParameterSpace, load_segment
from pedopt.sim.rig import Rig, build_rig, load_rig_spec

REPO = Path(__file__).resolve().parent.parent
BOTTOMING = {"leg": 0.024, "thigh": 0.021}  # m, Table 4 second skin points


def read(path: Path) -> dict:
    return tomllib.loads(path.read_text())


def shipped_model_dict(segment: str) -> dict:
    return read(REPO / "configs" / f"{segment}.toml")


def shipped_rig_dict(segment: str) -> dict:
    return read(REPO / "configs" / "rigs" / f"ivarsson_{segment}.toml")


@cache
def shipped(segment: str) -> tuple:
    model = load_segment(segment)
    return model, ParameterSpace(model, BOTTOMING[segment])


@cache
def shipped_rig(segment: str, location: str) -> Rig:
    return build_rig(
        shipped(segment)[0],
        load_rig_spec(f"ivarsson_{segment}"),
        configuration=f"{segment}_{location}",
        location=location,
    )


def write(directory: Path, name: str, data: dict) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def uniform_model_dict(
    n: int,
    *,
    length_mm: float = 360.0,
    mass_kg: float = 1.2,
    skin: bool = False,
    offset_mm: float = 12.0,
    n_points: int = 4,
) -> dict:
    """A straight, uniform beam-like chain of n equal sections (a bone with no skin)."""
    lengths = np.full(n, length_mm / n)
    z = np.concatenate([[0.0], np.cumsum(lengths)])
    m = mass_kg / n
    # a slender cylinder's section inertia about a transverse axis, plus a little
    i_t = m * (lengths[0] * 1e-3) ** 2 / 12.0 + 1e-5
    sections = [
        {
            "name": f"S{i + 1}",
            "mass_kg": m,
            "inertia_kgm2": [i_t, i_t, 1e-5],
            "cg_mm": [0.0, 0.0, 0.5 * (z[i] + z[i + 1])],
        }
        for i in range(n)
    ]
    joints = [
        {
            "name": f"j{i + 1}",
            "between": [f"S{i + 1}", f"S{i + 2}"],
            "position_mm": [0.0, 0.0, z[i + 1]],
        }
        for i in range(n - 1)
    ]
    k = n_points - 1
    data = {
        "segment": "beam",
        "bending_plane": "latero-medial",
        "sections": sections,
        "landmarks": {
            "proximal": "end_a",
            "distal": "end_b",
            "proximal_centre_mm": [0.0, 0.0, 0.0],
            "distal_centre_mm": [0.0, 0.0, length_mm],
        },
        "joints": joints,
        "surface": {
            "offset_mm": [offset_mm] * (n + 1),
            "facet_width_mm": 40.0,
            "facet_length_mm": 2.0,
        },
        "restraints": {
            "names": [j["name"] for j in joints],
            "n_points": n_points,
            "last_point": [0.6, 5000.0],
        },
        "bounds": {
            "angle_increment_rad": [[0.001, 0.1]] * k,
            "moment_increment_Nm": [[1.0, 300.0]] * k,
            "damping_Nms": [0.0, 5.0],
        },
    }
    if skin:
        data["skin"] = {"bottoming_stress_Pa": 2.0e5, "last_point": [0.06, 5.0e8]}
        data["bounds"]["skin_penetration_1_m"] = [0.001, 0.008]
        data["bounds"]["skin_stress_1_Pa"] = [1000.0, 150000.0]
    return data


def pivot_pad_rig_dict(*, speed: float = 1.0, bearing: str = "distal") -> dict:
    """Pivots (one end on a linear bearing), a mid-span nose struck through a foam pad."""
    return {
        "name": "pivot_pad",
        "supports": {
            "kind": "pivots",
            "inset_mm": [20.0, 20.0],
            "drop_mm": 0.0,
            "cup_mass_kg": 0.3,
            "cup_inertia_kgm2": 3.0e-4,
            "axial_bearing": bearing,
        },
        "loading": {"kind": "three_point", "position": 0.5, "nose_radius_mm": 25.0},
        "pad": {
            "thickness_mm": 15.0,
            "penetration_mm": [2.0, 6.0, 12.0],
            "stress_Pa": [2.0e5, 1.5e6, 4.0e7],
        },
        "motion": {"speed_m_s": speed},
        "measurement": {"quantity": "force", "force": "impactor"},
    }


def four_point_rig_dict(*, speed: float = 2.0, spacing_mm: float = 110.0) -> dict:
    """Rollers on plates and a two-nosed impactor, as for isolated tibiae."""
    return {
        "name": "four_point",
        "supports": {
            "kind": "rollers",
            "inset_mm": [15.0, 15.0],
            "drop_mm": 0.0,
            "cup_mass_kg": 0.2,
            "cup_inertia_kgm2": 2.0e-4,
            "roller": "rolling",
        },
        "contact": {"grip_stiffness_N_m": 1.0e7, "grip_damping_Ns_m": 1000.0},
        "loading": {
            "kind": "four_point",
            "position": 0.5,
            "nose_radius_mm": 12.0,
            "nose_spacing_mm": spacing_mm,
        },
        "pad": {"thickness_mm": 4.0, "penetration_mm": [0.5, 2.0], "stress_Pa": [4e5, 6e7]},
        "motion": {"speed_m_s": speed},
    }


def load(tmp: Path, model: dict, rig: dict, location: str = "") -> tuple:
    """Write a model and a rig dict, read them back; return (model, space, rig)."""
    model_obj = load_segment(model["segment"], write(tmp, "model", copy.deepcopy(model)))
    spec = load_rig_spec(write(tmp, "rig", copy.deepcopy(rig)))
    space = ParameterSpace(model_obj, BOTTOMING["leg"] if model_obj.skin is not None else None)
    return model_obj, space, build_rig(model_obj, spec, configuration="case", location=location)


def random_designs(space: ParameterSpace, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return space.lower + rng.random((n, space.n_var)) * (space.upper - space.lower)


def hand_made_result(deflection_m, moment, elastic, damping, status=None):
    """A SimulationResult of hand-made moment, elastic and damping histories (N, S[, 3])."""
    from pedopt.sim.types import OK, SimulationResult

    n, s = moment.shape
    nan = np.full((n, s, 2), np.nan)
    return SimulationResult(
        configuration="leg_mid_span",
        restraint_names=("prox", "mid", "distal"),
        time=np.arange(s) * 1e-4,
        deflection=np.broadcast_to(deflection_m, (n, s)).copy(),
        ram_force=np.zeros((n, s)),
        support_force=np.zeros((n, s)),
        axial_force=np.zeros((n, s)),
        reaction=nan,
        arm=nan,
        moment=moment,
        angle=np.zeros((n, s, 3)),
        elastic=elastic,
        damping=damping,
        energy=np.zeros((n, s, 10)),
        status=np.full(n, OK, dtype=np.int8) if status is None else np.asarray(status, np.int8),
    )
