"""Decision variables of a segment model: names, bounds, and decoding into characteristics.

Restraint loading points are encoded as positive increments over the previous
point (``prox_angle_2`` is the angle of point 2 minus that of point 1), so every
vector inside the bounds decodes to a monotone characteristic through the
origin and below the fixed last point. The skin's free first point is encoded
directly; its bounds lie below the fixed second (bottoming-out) point. The
variable count follows from the model file: per restraint ``2 (K - 1) + 1``, plus
two skin variables when the model has skin, plus one when its contact damping is
a variable (leg 29, thigh 23 for the shipped files).

A restraint whose bounds are given as stiffness (Nm/rad, a study's ``[bounds]
restraint_stiffness_Nm_per_rad``) has ``{r}_stiffness_k`` in place of ``{r}_moment_k``:
the slope of segment k, whose moment increment is that stiffness times the angle
increment. Both stay positive inside the box, so the characteristic stays monotone, and
the box is refused unless its stiffest, longest corner stays below the fixed last point.

A model without skin may make its rig's pad a variable (a study's ``[bounds]
pad_stress_scale``): ``pad_stress_scale`` multiplies the pad's stress table, whose
penetrations stay the rig's, so every value inside the box is a monotone pad. The decoded
pad takes the contact slot of the characteristics (``contact = "pad"``); no skin trick
ties it to a corridor.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from pedopt.errors import UserError
from pedopt.model.segment import SegmentModel


@dataclass(frozen=True)
class Characteristics:
    """Decoded characteristics of N designs (leading batch axis).

    Tables exclude the origin, which every characteristic passes through, and
    include the fixed last point(s). A model without skin has empty (N, 0) skin
    tables: its contact characteristic is the rig's pad.
    """

    restraint_angle: np.ndarray  # (N, J, K) rad
    restraint_moment: np.ndarray  # (N, J, K) Nm
    damping: np.ndarray  # (N, J) Nms
    skin_penetration: np.ndarray  # (N, 3) m, or (N, 0)
    skin_stress: np.ndarray  # (N, 3) Pa, or (N, 0)
    skin_damping: np.ndarray  # (N,) Pa s/m
    # what the contact tables are: the model's skin, or a rig's pad (:meth:`as_pad`); not a
    # field, so code that walks the array fields meets arrays only
    contact = "skin"

    def as_pad(self) -> Characteristics:
        """These characteristics, their contact tables labelled as a rig's pad."""
        object.__setattr__(self, "contact", "pad")
        return self

    @property
    def n_designs(self) -> int:
        return self.damping.shape[0]

    def tables(self, i: int, restraint_names: Sequence[str]) -> dict[str, Any]:
        """Design i's characteristics as unit-labelled tables, origin included."""
        out: dict[str, Any] = {}
        for k, r in enumerate(restraint_names):
            out[f"{r}_restraint"] = {
                "angle_rad": [0.0, *self.restraint_angle[i, k].tolist()],
                "moment_Nm": [0.0, *self.restraint_moment[i, k].tolist()],
                "damping_Nms": float(self.damping[i, k]),
                "mirrored": "odd: M(-phi) = -M(phi)",
            }
        if self.skin_penetration.shape[1] and self.contact == "pad":
            out["pad"] = {
                "penetration_m": [0.0, *self.skin_penetration[i].tolist()],
                "stress_Pa": [0.0, *self.skin_stress[i].tolist()],
            }
        elif self.skin_penetration.shape[1]:
            out["skin"] = {
                "penetration_m": [0.0, *self.skin_penetration[i].tolist()],
                "stress_Pa": [0.0, *self.skin_stress[i].tolist()],
                "damping_Pa_s_m": float(self.skin_damping[i]),
            }
        return out

    def take(self, index: Sequence[int] | np.ndarray) -> Characteristics:
        """The characteristics of a subset of designs."""
        idx = np.asarray(index)
        out = Characteristics(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))
        return out.as_pad() if self.contact == "pad" else out


def _numbers(value: Any, shape: tuple[int, ...], where: str, expected: str) -> np.ndarray:
    """A bounds entry as finite floats of ``shape``, else one line (text is not a number)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.empty(0)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise UserError(f"{where}: expected {expected}, got {value!r}")
    return arr


def _pairs(value: Any, n: int, where: str) -> np.ndarray:
    return _numbers(value, (n, 2), where, f"{n} [low, high] pairs of numbers")


class ParameterSpace:
    """The named, bounded decision variables of one segment model."""

    def __init__(
        self,
        model: SegmentModel,
        bottoming_out_m: float | None,
        stiffness_Nm_per_rad: dict[str, Any] | None = None,
        stiffness_where: str = "bounds.restraint_stiffness_Nm_per_rad",
        pad: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """``stiffness_Nm_per_rad`` maps restraints to their stiffness bounds (Nm/rad): one
        [low, high] or K - 1 pairs; ``stiffness_where`` names them in errors. ``pad``
        (penetration m (P,), stress Pa (P,), [low, high] of the scale) makes the rig's pad
        a variable, for a model without skin."""
        self.model = model
        self.segment = model.segment
        self.restraints = model.restraint_names
        self.n_restraints = len(self.restraints)
        self.n_points = model.n_restraint_points
        self.n_free = self.n_points - 1
        self.has_skin = model.skin is not None
        self.skin_damping_variable = model.skin_damping_is_variable
        b = model.bounds
        where = f"{model.source_path}: bounds"
        angle_b = _pairs(b["angle_increment_rad"], self.n_free, f"{where}.angle_increment_rad")
        moment_b = _pairs(b["moment_increment_Nm"], self.n_free, f"{where}.moment_increment_Nm")
        for key, arr in (("angle_increment_rad", angle_b), ("moment_increment_Nm", moment_b)):
            if np.any(arr[:, 0] <= 0):
                raise UserError(f"{where}.{key}: lower bounds must be > 0 (strictly monotone)")
        last_angle, last_moment = model.restraint_last_point
        if angle_b[:, 1].sum() >= last_angle:
            raise UserError(
                f"{where}.angle_increment_rad: upper bounds sum to "
                f"{angle_b[:, 1].sum():.4g} rad, must stay below the fixed last "
                f"point {last_angle:g} rad"
            )
        if moment_b[:, 1].sum() >= last_moment:
            raise UserError(
                f"{where}.moment_increment_Nm: upper bounds sum to "
                f"{moment_b[:, 1].sum():.4g} Nm, must stay below the fixed last "
                f"point {last_moment:g} Nm"
            )
        damping_b = _numbers(b["damping_Nms"], (2,), f"{where}.damping_Nms", "[low, high]")
        stiffness = self._stiffness_bounds(
            stiffness_Nm_per_rad or {}, angle_b, last_moment, stiffness_where
        )
        self.stiffness_restraints = np.array([r in stiffness for r in self.restraints], bool)
        names: list[str] = []
        lower: list[float] = []
        upper: list[float] = []
        for r in self.restraints:
            for k in range(self.n_free):
                names.append(f"{r}_angle_{k + 1}")
                lower.append(angle_b[k, 0])
                upper.append(angle_b[k, 1])
            kind, second = ("stiffness", stiffness[r]) if r in stiffness else ("moment", moment_b)
            for k in range(self.n_free):
                names.append(f"{r}_{kind}_{k + 1}")
                lower.append(second[k, 0])
                upper.append(second[k, 1])
            names.append(f"{r}_damping")
            lower.append(float(damping_b[0]))
            upper.append(float(damping_b[1]))
        self.bottoming_out_m = None if bottoming_out_m is None else float(bottoming_out_m)
        if self.has_skin:
            if self.bottoming_out_m is None:
                raise UserError(
                    f"{model.source_path}: the skin's second point needs the corridors' "
                    "bottoming-out deflection, and none was given"
                )
            pen_b = _numbers(
                b["skin_penetration_1_m"], (2,), f"{where}.skin_penetration_1_m", "[low, high]"
            )
            stress_b = _numbers(
                b["skin_stress_1_Pa"], (2,), f"{where}.skin_stress_1_Pa", "[low, high]"
            )
            if not 0 < pen_b[1] < self.bottoming_out_m:
                raise UserError(
                    f"{where}.skin_penetration_1_m: upper bound {pen_b[1]:g} m must lie "
                    f"below the bottoming-out penetration {self.bottoming_out_m:g} m"
                )
            if not 0 < stress_b[1] < model.skin.bottoming_stress_Pa:
                raise UserError(
                    f"{where}.skin_stress_1_Pa: upper bound {stress_b[1]:g} Pa must lie "
                    f"below the bottoming-out stress {model.skin.bottoming_stress_Pa:g} Pa"
                )
            names += ["skin_penetration_1", "skin_stress_1"]
            lower += [pen_b[0], stress_b[0]]
            upper += [pen_b[1], stress_b[1]]
            if self.skin_damping_variable:
                damp_b = _numbers(
                    b["skin_damping_Pa_s_m"], (2,), f"{where}.skin_damping_Pa_s_m", "[low, high]"
                )
                names.append("skin_damping")
                lower.append(float(damp_b[0]))
                upper.append(float(damp_b[1]))
        self.pad = self._pad_variable(pad, names, lower, upper)
        self.names: list[str] = names
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        bad = np.flatnonzero(~(self.lower < self.upper) | (self.lower < 0))
        if bad.size:
            i = bad[0]
            raise UserError(
                f"{where}: bounds of {names[i]} are [{self.lower[i]:g}, "
                f"{self.upper[i]:g}]; expected 0 <= lower < upper"
            )

    def _pad_variable(
        self, pad: Any, names: list[str], lower: list[float], upper: list[float]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Append ``pad_stress_scale`` when the pad is a variable (never beside skin)."""
        if pad is None:
            return None
        if self.has_skin:
            raise UserError(
                f"{self.model.source_path}: the model has skin; a pad variable is for a model "
                "without skin"
            )
        names.append("pad_stress_scale")
        lower.append(float(pad[2][0]))
        upper.append(float(pad[2][1]))
        return pad

    def _stiffness_bounds(
        self, given: dict[str, Any], angle_b: np.ndarray, last_moment: float, field: str
    ) -> dict[str, np.ndarray]:
        """Checked stiffness bounds (K - 1, 2) per restraint, Nm/rad."""
        out: dict[str, np.ndarray] = {}
        for r, value in given.items():
            where = f"{field} ({r})"
            if r not in self.restraints:
                raise UserError(
                    f"{where}: {r!r} is not a restraint of {self.model.source_path}; expected "
                    f"one of {', '.join(self.restraints)}"
                )
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                arr = np.empty(0)
            if arr.shape == (2,):
                arr = np.tile(arr, (self.n_free, 1))  # one range for every segment
            arr = _pairs(arr, self.n_free, where)
            if np.any(arr[:, 0] <= 0) or np.any(arr[:, 0] >= arr[:, 1]):
                raise UserError(f"{where}: expected 0 < low < high Nm/rad, got {value!r}")
            reach = float((arr[:, 1] * angle_b[:, 1]).sum())
            if reach >= last_moment:
                raise UserError(
                    f"{where}: the stiffest, longest corner reaches {reach:.4g} Nm (upper "
                    f"stiffness x upper angle increment, summed), at or above the fixed last "
                    f"point {last_moment:g} Nm; expected lower upper bounds"
                )
            out[r] = arr
        return out

    @property
    def n_var(self) -> int:
        return len(self.names)

    def units(self, name: str) -> str:
        """Unit of a variable, for tables and plots."""
        if "_stiffness_" in name:
            return "Nm/rad"
        if name == "pad_stress_scale":
            return "-"
        if "_angle_" in name:
            return "rad"
        if "_moment_" in name:
            return "Nm"
        if name == "skin_damping":
            return "Pa s/m"
        if name.endswith("_damping"):
            return "Nms"
        return "m" if name == "skin_penetration_1" else "Pa"

    def check(self, X: np.ndarray, *, check_bounds: bool = True) -> np.ndarray:
        """Return ``X`` as a float (N, n_var) array, or raise naming the bad row and column."""
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self.n_var:
            raise UserError(
                f"design array has shape {X.shape}; expected (N, {self.n_var}) "
                f"for the {self.segment} ({self.n_var} variables)"
            )
        bad = ~np.isfinite(X)
        if check_bounds:
            tol = 1e-12 * np.maximum(np.abs(self.upper), 1.0)
            bad |= (self.lower - tol > X) | (tol + self.upper < X)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise UserError(
                f"design {row}, variable {self.names[col]} = {float(X[row, col]):g}; "
                f"expected a finite value in [{self.lower[col]:g}, {self.upper[col]:g}] "
                f"{self.units(self.names[col])}"
            )
        return X

    def decode(self, X: np.ndarray, *, check_bounds: bool = True) -> Characteristics:
        """Decode designs (N, n_var) into piecewise-linear characteristics."""
        X = self.check(X, check_bounds=check_bounds)
        n = X.shape[0]
        J = self.n_restraints
        per = 2 * self.n_free + 1
        block = X[:, : J * per].reshape(n, J, per)
        last_angle, last_moment = self.model.restraint_last_point
        angle = np.empty((n, J, self.n_points))
        moment = np.empty((n, J, self.n_points))
        angle[:, :, :-1] = np.cumsum(block[:, :, : self.n_free], axis=2)
        second = block[:, :, self.n_free : 2 * self.n_free]
        if self.stiffness_restraints.any():  # stiffness x angle increment = moment increment
            stiff = self.stiffness_restraints[None, :, None]
            second = np.where(stiff, second * block[:, :, : self.n_free], second)
        moment[:, :, :-1] = np.cumsum(second, axis=2)
        angle[:, :, -1] = last_angle
        moment[:, :, -1] = last_moment
        skin = self.model.skin
        if self.pad is not None:  # the rig's pad, its stress table scaled per design
            pen = np.repeat(self.pad[0][None, :], n, axis=0)
            stress = X[:, -1:] * self.pad[1][None, :]
            pad = Characteristics(angle, moment, block[:, :, -1].copy(), pen, stress, np.zeros(n))
            return pad.as_pad()
        if skin is None:
            pen = stress = np.empty((n, 0))
            skin_damping = np.zeros(n)
        else:
            i = J * per
            pen = np.column_stack(
                [X[:, i], np.full(n, self.bottoming_out_m), np.full(n, skin.last_point[0])]
            )
            stress = np.column_stack(
                [X[:, i + 1], np.full(n, skin.bottoming_stress_Pa), np.full(n, skin.last_point[1])]
            )
            if self.skin_damping_variable:
                skin_damping = X[:, i + 2].copy()
            else:
                skin_damping = np.full(n, skin.damping_Pa_s_m)
        return Characteristics(angle, moment, block[:, :, -1].copy(), pen, stress, skin_damping)

    def encode(self, chars: Characteristics) -> np.ndarray:
        """Inverse of :meth:`decode` (exact to rounding of the increments)."""
        n = chars.n_designs
        inc_a = np.diff(chars.restraint_angle[:, :, :-1], axis=2, prepend=0.0)
        inc_m = np.diff(chars.restraint_moment[:, :, :-1], axis=2, prepend=0.0)
        if self.stiffness_restraints.any():
            inc_m = np.where(self.stiffness_restraints[None, :, None], inc_m / inc_a, inc_m)
        block = np.concatenate([inc_a, inc_m, chars.damping[:, :, None]], axis=2)
        cols = [block.reshape(n, -1)]
        if self.pad is not None:
            cols.append(chars.skin_stress[:, -1:] / self.pad[1][-1])
        if self.has_skin:
            cols += [chars.skin_penetration[:, :1], chars.skin_stress[:, :1]]
            if self.skin_damping_variable:
                cols.append(chars.skin_damping[:, None])
        return np.concatenate(cols, axis=1)

    def to_frame(self, X: np.ndarray) -> pd.DataFrame:
        """Designs as a DataFrame with the variable names as columns."""
        return pd.DataFrame(self.check(X, check_bounds=False), columns=self.names)

    def from_frame(self, frame: pd.DataFrame, *, check_bounds: bool = True) -> np.ndarray:
        """Designs from a DataFrame holding every variable column (extra columns ignored)."""
        missing = [c for c in self.names if c not in frame.columns]
        if missing:
            raise UserError(
                f"design table lacks {len(missing)} {self.segment} variable "
                f"column(s): {', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''}"
            )
        for name in self.names:
            numeric = pd.to_numeric(frame[name], errors="coerce")
            bad = numeric.isna() & frame[name].notna()
            if bad.any():
                row = int(np.flatnonzero(bad.to_numpy())[0])
                raise UserError(
                    f"design table: column {name!r}, row {row + 1} holds "
                    f"{frame[name].iloc[row]!r}; expected a number"
                )
        X = frame[self.names].apply(pd.to_numeric).to_numpy(dtype=float)
        return self.check(X, check_bounds=check_bounds)

    def table4(self) -> np.ndarray:
        """The paper's Table 4 design (``[table4]`` of the model file), else the box centre."""
        t = self.model.table4
        if not t:
            return self.midpoint()
        angle = np.stack([np.asarray(t[f"{r}_angles_rad"], float) for r in self.restraints])
        moment = np.stack([np.asarray(t[f"{r}_moments_Nm"], float) for r in self.restraints])
        damping = np.asarray([t[f"{r}_damping_Nms"] for r in self.restraints], float)
        last = self.model.restraint_last_point
        J = self.n_restraints
        if self.pad is not None:
            return self.midpoint()  # the paper's Table 4 has no pad
        if self.has_skin:
            pen = np.asarray([[t["skin_point_1"][0], self.bottoming_out_m, 0.0]])
            stress = np.asarray([[t["skin_point_1"][1], 0.0, 0.0]])
        else:
            pen = stress = np.empty((1, 0))
        skin_damping = np.asarray([float(t.get("skin_damping_Pa_s_m", 0.0))])
        if self.skin_damping_variable:
            skin_damping = np.clip(skin_damping, self.lower[-1], self.upper[-1])
        chars = Characteristics(
            np.concatenate([angle, np.full((J, 1), last[0])], axis=1)[None],
            np.concatenate([moment, np.full((J, 1), last[1])], axis=1)[None],
            damping[None],
            pen,
            stress,
            skin_damping,
        )
        return self.check(self.encode(chars))

    def midpoint(self) -> np.ndarray:
        """The centre of the box (a neutral starting design)."""
        return 0.5 * (self.lower + self.upper)[None, :]
