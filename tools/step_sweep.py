"""The moment's error over random designs at candidate steps, against a fine step.

For each shipped configuration, the parameter space's bounds, the Table 4 design and
``--designs`` random designs (seed 5) run at ``--speed`` with each step of ``--dt`` and
at a fine reference step (2.5e-6 s; 1e-5 s below 1 m/s, where the cases are long). Prints,
per step, the diverged designs and the median, 95th percentile and largest RMS error of
the moment, in % of each design's peak. The numbers of docs/notes/numerics-versions.md
(version 3) came from it: ``--reference-from FILE`` reads the reference of another
checkout (``--save-reference FILE`` writes one), so two kernels are judged against the
same curves.

    python tools/step_sweep.py --speed 1.5 --dt 1e-5,3.3333333333333335e-05 --designs 64
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from pedopt.sim.simulate import simulate  # noqa: E402
from pedopt.study import load_study  # noqa: E402


def rms_errors(res, ref) -> np.ndarray:
    """Each design's RMS moment error (% of the reference's peak), designs both ran."""
    out = []
    for i in np.flatnonzero((res.status == 0) & (ref.status == 0)):
        ok = np.isfinite(ref.moment[i]) & np.isfinite(res.moment[i])
        peak = np.abs(ref.moment[i, ok]).max()
        out.append(np.sqrt(np.mean((res.moment[i, ok] - ref.moment[i, ok]) ** 2)) / peak * 100)
    return np.array(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, required=True, help="ram speed, m/s")
    parser.add_argument("--dt", required=True, help="comma-separated steps, s")
    parser.add_argument("--designs", type=int, default=64, help="random designs (default 64)")
    parser.add_argument("--save-reference", type=Path, help="write the reference curves here")
    parser.add_argument("--reference-from", type=Path, help="read the reference curves here")
    args = parser.parse_args(argv)
    steps = [float(x) for x in args.dt.split(",")]
    fine = 2.5e-6 if args.speed >= 1.0 else 1e-5
    saved = pickle.loads(args.reference_from.read_bytes()) if args.reference_from else {}
    made = {}
    for segment in ("leg", "thigh"):
        study = load_study(segment)
        space = study.space
        rng = np.random.default_rng(5)
        unit = rng.random((args.designs, space.n_var))
        X = np.vstack([space.lower, space.upper, space.table4()])
        X = np.vstack([X, space.lower + unit * (space.upper - space.lower)])
        chars = space.decode(X)
        for name, rig in study.rigs.items():
            base = study.sim_options(name, ram_speed=args.speed, engine="numba")
            base = dataclasses.replace(base, output_interval=1e-4)
            ref = saved.get(name) or simulate(rig, chars, dataclasses.replace(base, dt=fine))
            made[name] = ref
            cells = [f"{name}: reference {np.sum(ref.status == 0)}/{len(X)} ran"]
            for dt in steps:
                res = simulate(rig, chars, dataclasses.replace(base, dt=dt))
                e = rms_errors(res, ref)
                cells.append(
                    f"dt {dt:.3g} s: {np.sum(res.status == 1)} diverged, RMS median "
                    f"{np.median(e):.4f} %, p95 {np.percentile(e, 95):.4f} %, max {e.max():.4f} %"
                )
            print(" | ".join(cells), flush=True)
    if args.save_reference:
        args.save_reference.write_bytes(pickle.dumps(made))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
