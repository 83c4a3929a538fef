"""Per-curve preparation of raw specimen channels before a corridor is built.

Raw test channels start before contact, carry a preload or start-up artefact, may be
recorded with the opposite sign and run past fracture. ``corridors build`` applies these
small pure functions to each included curve, in this order, and records what each did:

1. :func:`check_signs` (after any ``--flip-y``): pedopt's corridors load positively (the
   segment moment and the ram force rise on loading). A curve's sign is the sign of its
   largest excursion from its first sample, ``y[i] - y[0]`` at the ``i`` of largest
   ``|y - y[0]|``; a curve of negative sign is refused, naming its file and
   ``--flip-y``.
2. :func:`align_contact` (``--contact-threshold N``, ``--contact-baseline``): see its
   docstring for the rule. x (and the time, if read) is shifted so that contact is 0,
   the baseline is subtracted from y, and the samples before contact are dropped.
3. :func:`cut_at_failure` (``--cut-at-failure peak`` or ``drop:K``): the curve is cut at
   its failure point, which is kept.

Afterwards the curves are scaled (EESV) like any other; :func:`moment_arm_from_rig`
turns a force at failure into a moment, and :func:`mean_motion` averages the
displacement-time histories into a rig's motion table.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pedopt.errors import UserError

BASELINES: tuple[str, ...] = ("pre", "first", "none")
DEFAULT_BASELINE = "pre"
FAILURE_SYNTAX = "peak or drop:K (K in % of the curve's peak, 0 < K < 100)"


@dataclass(frozen=True)
class Curve:
    """One specimen curve in read order: x, y and, if read, the time of each sample (ms)."""

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray | None = None

    def take(self, sl: slice) -> Curve:
        return Curve(self.x[sl], self.y[sl], None if self.t is None else self.t[sl])


@dataclass(frozen=True)
class Contact:
    """What :func:`align_contact` did to one curve (x and y in the curve's own units)."""

    onset_index: int  # the onset sample, now the first
    x_shift: float  # subtracted from x
    baseline: float  # subtracted from y
    time_shift: float | None  # subtracted from t (ms)
    crossing_index: int  # first sample of the final run at or above the threshold
    at_baseline: bool  # False: never at the baseline before the crossing (onset = sample 0)


@dataclass(frozen=True)
class Failure:
    """A failure point: the sample a curve was cut at (unscaled units)."""

    index: int
    x: float
    y: float
    time: float | None


# --------------------------------------------------------------------------- signs


def excursion_sign(y: np.ndarray) -> float:
    """Sign (+1, -1, 0) of the largest excursion of ``y`` from its first sample."""
    d = np.asarray(y, float) - float(y[0])
    return float(np.sign(d[int(np.argmax(np.abs(d)))]))


def parse_flip(text: str | None) -> tuple[str, ...] | str:
    """``--flip-y``: ``all``, or specimen ids separated by commas; ``()`` without it."""
    if text is None:
        return ()
    if text.strip().lower() == "all":
        return "all"
    ids = tuple(p.strip() for p in text.split(","))
    if not ids or not all(ids):
        raise UserError(f"--flip-y {text!r}; expected specimen ids separated by commas, or all")
    return ids


def check_signs(
    curves: dict[str, Curve], files: dict[str, str], flip: tuple[str, ...] | str = ()
) -> tuple[dict[str, Curve], list[str]]:
    """The curves with the named ones flipped (y -> -y), and the ids flipped.

    Refuses an unknown id in ``flip`` and any curve whose excursion is negative after the
    flips (see the module docstring), naming the files and the fix.
    """
    ids = list(curves) if flip == "all" else list(flip)
    unknown = [i for i in ids if i not in curves]
    if unknown:
        raise UserError(
            f"--flip-y names {', '.join(unknown)}, not an included specimen; expected ids "
            f"among {', '.join(curves)}"
        )
    out = {sid: Curve(c.x, -c.y, c.t) if sid in ids else c for sid, c in curves.items()}
    negative = [sid for sid, c in out.items() if excursion_sign(c.y) < 0]
    if negative:
        named = ", ".join(f"{files[s]} ({s})" for s in negative)
        fix = "all" if len(negative) == len(out) else ",".join(negative)
        others = (
            "every curve"
            if len(negative) == len(out)
            else f"while {len(out) - len(negative)} other(s) are positive"
        )
        raise UserError(
            f"{named}: the loading part is negative ({others}); expected positive loading; "
            f"if the channel's sign convention is reversed, use --flip-y {fix}"
        )
    return out, ids


# --------------------------------------------------------------------------- contact


def _crossing(s: np.ndarray, threshold: float) -> int:
    """First sample of the last run at or above ``threshold`` that reaches the peak of s."""
    peak = int(np.argmax(s))
    below = np.nonzero(s[: peak + 1] < threshold)[0]
    return int(below[-1]) + 1 if below.size else 0


def _onset(s: np.ndarray, crossing: int) -> tuple[int, bool]:
    """Last sample at or before ``crossing`` with s <= 0; (0, False) if there is none."""
    at = np.nonzero(s[: crossing + 1] <= 0.0)[0]
    return (int(at[-1]), True) if at.size else (0, False)


def align_contact(
    curve: Curve, threshold: float, baseline: str = DEFAULT_BASELINE, *, label: str = "curve"
) -> tuple[Curve, Contact]:
    """The curve from first contact on, with contact at x = 0 (and t = 0), and the record.

    The rule, with s = y - b the signal less its baseline b:

    - the **crossing** is the first sample of the last run of samples with s >= threshold
      that ends at the peak of s (a pre-contact artefact that passes the threshold and
      falls back is skipped);
    - the **onset** is the last sample at or before the crossing with s <= 0 (the signal
      at or below its baseline level); if there is none, the first sample;
    - b: ``none`` 0; ``first`` the first sample; ``pre`` the median of the samples before
      the onset, the onset first located with b = the median of the samples before the
      crossing of y - y[0], then located again with the final b (medians: robust to a
      start-up spike and to the few rising samples just before the crossing).

    x is shifted by its value at the onset (a deflection channel's travel, or the time),
    the time (if read) likewise, y by b; samples before the onset are dropped. With
    Gaussian noise of SD sigma and a loading slope k at contact, the onset found lies at
    most about 3 sigma / k after the true one, and a few samples before it (the noise
    stays above the baseline for n samples in a row with probability 2^-n): within
    3 sigma / k + 8 samples in the tests.
    """
    if not (math.isfinite(threshold) and threshold > 0):
        raise UserError(f"--contact-threshold {threshold!r}; expected a positive number")
    if baseline not in BASELINES:
        raise UserError(f"--contact-baseline {baseline!r}; expected one of {', '.join(BASELINES)}")
    y = np.asarray(curve.y, float)
    if baseline == "none":
        b = 0.0
    elif baseline == "first":
        b = float(y[0])
    else:
        c0 = _crossing(y - y[0], threshold)
        b = float(np.median(y[: max(c0, 1)]))
        o0, _ = _onset(y - b, _crossing(y - b, threshold))
        b = float(np.median(y[: max(o0, 1)]))
    s = y - b
    if float(np.max(s)) < threshold:
        raise UserError(
            f"{label}: the signal less its baseline ({baseline}, {b:.6g}) peaks at "
            f"{float(np.max(s)):.6g}, under --contact-threshold {threshold:g}; expected a "
            "threshold below the loading peak"
        )
    crossing = _crossing(s, threshold)
    if crossing == 0:
        raise UserError(
            f"{label}: the signal less its baseline ({baseline}, {b:.6g}) is at or above "
            f"--contact-threshold {threshold:g} from its first sample: no pre-contact part; "
            "expected samples before contact (or another --contact-baseline, or no "
            "--contact-threshold for curves that start at contact)"
        )
    onset, at_baseline = _onset(s, crossing)
    x0 = float(curve.x[onset])
    t0 = None if curve.t is None else float(curve.t[onset])
    aligned = Curve(
        curve.x[onset:] - x0, s[onset:], None if curve.t is None else curve.t[onset:] - t0
    )
    return aligned, Contact(onset, x0, b, t0, crossing, at_baseline)


# --------------------------------------------------------------------------- failure


def parse_failure(text: str | None) -> tuple[str, float] | None:
    """``--cut-at-failure``: ('peak', 0) or ('drop', K); None without it."""
    if text is None:
        return None
    t = text.strip().lower()
    if t == "peak":
        return ("peak", 0.0)
    m = re.fullmatch(r"drop:([0-9]*\.?[0-9]+)%?", t)
    if m and 0 < float(m.group(1)) < 100:
        return ("drop", float(m.group(1)))
    raise UserError(f"--cut-at-failure {text!r}; expected {FAILURE_SYNTAX}, e.g. drop:20")


def describe_failure(rule: tuple[str, float]) -> str:
    """The rule in words, for the sidecar's ``method``."""
    if rule[0] == "peak":
        return "peak: the curve's largest y after contact"
    return (
        f"drop:{rule[1]:g}: the running maximum of y at the first sample where y has fallen "
        f"below it by {rule[1]:g} % of the curve's largest y"
    )


def cut_at_failure(curve: Curve, rule: tuple[str, float]) -> tuple[Curve, Failure | None]:
    """The curve up to and including its failure sample, and that sample.

    ``peak``: the sample of largest y. ``drop:K``: scanning in test order, the first
    sample where y has fallen below the largest y so far by K % of the curve's largest
    y; the failure is that running maximum's sample (the last peak before the first
    drop). K is a fraction of the overall peak, not of the running maximum, so that the
    noise of a curve's first samples is not taken for a fracture. A curve without such
    a drop is returned whole, with None.
    """
    y = np.asarray(curve.y, float)
    if rule[0] == "peak":
        i = int(np.argmax(y))
    else:
        running = np.maximum.accumulate(y)
        hit = np.nonzero(running - y >= rule[1] / 100.0 * float(np.max(y)))[0]
        if not hit.size:
            return curve, None
        i = int(np.argmax(y[: hit[0] + 1]))
    t = None if curve.t is None else float(curve.t[i])
    return curve.take(slice(0, i + 1)), Failure(i, float(curve.x[i]), float(y[i]), t)


RAW_START_SHARE = 0.02
"""A curve whose first samples sit above this share of its peak looks like a raw channel
with a pre-contact offset (an assumption: a prepared curve starts at about 0)."""
RAW_FALL_SHARE = 0.5
"""A curve that ends below this share of its peak looks like it runs past a fracture."""


def raw_hints(curves: dict[str, Curve], *, aligned: bool, cut: bool, unit: str) -> list[str]:
    """One-line hints for curves that look raw while the matching step is not asked for.

    Without ``--contact-threshold``: curves whose first five samples' median is over
    :data:`RAW_START_SHARE` of the peak (an offset before contact). Without
    ``--cut-at-failure``: curves that end under :data:`RAW_FALL_SHARE` of their peak
    (a fracture and the record after it). A hint changes nothing; it names the option.
    """
    hints = []
    if not aligned:
        offset = {
            sid: float(np.median(c.y[:5]))
            for sid, c in curves.items()
            if np.median(c.y[:5]) > RAW_START_SHARE * float(np.max(c.y))
        }
        if offset:
            lo, hi = min(offset.values()), max(offset.values())
            hints.append(
                f"{len(offset)} of {len(curves)} curve(s) start at {lo:.4g}-{hi:.4g} {unit}, "
                f"over {RAW_START_SHARE:.0%} of their peak ({', '.join(offset)}): raw records "
                "with an offset before contact? --contact-threshold N aligns them at contact "
                "and removes it"
            )
    if not cut:
        fallen = [sid for sid, c in curves.items() if c.y[-1] < RAW_FALL_SHARE * float(np.max(c.y))]
        if fallen:
            hints.append(
                f"{len(fallen)} of {len(curves)} curve(s) end under {RAW_FALL_SHARE:.0%} of "
                f"their peak ({', '.join(fallen)}): fractures? --cut-at-failure peak (or "
                "drop:K) cuts them there and keeps the failure points"
            )
    return hints


# --------------------------------------------------------------------------- moment arm


def moment_arm_from_rig(rig: str | os.PathLike[str], ram_position: float) -> tuple[float, str]:
    """The lever arm (mm) that turns the rig's impactor force into the largest segment
    moment under quasi-static beam statics, and the formula used.

    Three-point (ram at a = p L from the proximal support, b = L - a): M = F a b / L.
    Four-point (each nose carries F/2; noses at u1, u2 = p L -+ s/2): the larger of the
    moments under the two noses, R1 u1 and R2 (L - u2), with R1 = F/2 (2L - u1 - u2) / L;
    for a centred impactor this is F a / 2, a = u1 the support-to-inner-load distance.
    The span L must be in the rig file (``supports.span_mm``); ``inset_mm`` makes the
    span depend on the model, which the build does not know.
    """
    from pedopt.sim.rig import load_rig_spec
    from pedopt.vocab import LOCATIONS

    spec = load_rig_spec(Path(rig))
    if spec.span_m is None:
        raise UserError(
            f"{rig}: supports.inset_mm: the span depends on the model's length; expected "
            "supports.span_mm for --rig, or give --moment-arm-mm"
        )
    p = spec.position
    if isinstance(p, str):
        p = ram_position if p == "corridor" else LOCATIONS[p]
    span = spec.span_m * 1e3
    if spec.loading == "three_point":
        a, b = p * span, (1.0 - p) * span
        return a * b / span, f"three-point: M = F a b / L (a {a:g} mm, b {b:g} mm, L {span:g} mm)"
    half = 0.5 * spec.nose_spacing_m * 1e3
    u1, u2 = p * span - half, p * span + half
    r1 = 0.5 * (2.0 * span - u1 - u2) / span
    arm = max(r1 * u1, (1.0 - r1) * (span - u2))
    return arm, (
        f"four-point: M = F x max(R1 u1, R2 (L - u2)) / F with R1/F = (2L - u1 - u2) / (2L) "
        f"(noses at {u1:g} and {u2:g} mm, L {span:g} mm; centred: M = F a / 2)"
    )


# --------------------------------------------------------------------------- motion


def mean_motion(
    histories: Sequence[tuple[np.ndarray, np.ndarray]], n_points: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """Mean displacement (mm) against time (ms) of (t, d) histories that start at (0, 0).

    The grid has ``n_points`` equally spaced times from 0 to the earliest end; each
    history is interpolated linearly. A mean that steps back (noise in the displacement
    channels) is replaced by its running maximum, since a rig's motion table must not
    move back; the count of points changed is returned.
    """
    end = min(float(t[-1]) for t, _ in histories)
    if not end > 0:
        raise UserError("the displacement-time histories share no time after contact")
    grid = np.linspace(0.0, end, n_points)
    mean = np.mean([np.interp(grid, t, d) for t, d in histories], axis=0)
    monotone = np.maximum.accumulate(mean)
    return grid, monotone, int(np.sum(monotone != mean))


def sanitise(value: str) -> str:
    """A metadata value as part of a configuration name: lower case, [a-z0-9_] only."""
    return re.sub(r"[^a-z0-9]+", "_", value.strip().lower()).strip("_")
