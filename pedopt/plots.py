"""Plots shared by several commands: simulated moment-deflection over a corridor band."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pedopt.corridors import Corridor, draw_corridor  # noqa: E402
from pedopt.io import atomic_savefig  # noqa: E402
from pedopt.sim.simulate import SimulationResult  # noqa: E402


def plot_moment_deflection(
    result: SimulationResult, corridor: Corridor, path: str | os.PathLike, max_lines: int = 20
) -> Path:
    """Segment moment vs ram deflection of each design, drawn over the corridor band."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    draw_corridor(ax, corridor)
    status = result.status_names()
    for i in range(min(result.n_designs, max_lines)):
        d = result.deflection[i] * 1e3
        ok = np.isfinite(d)
        ax.plot(
            d[ok],
            result.moment[i][ok],
            lw=1.6,
            label=f"design {i} ({status[i]})" if result.n_designs <= 8 else None,
        )
    ax.set_xlim(0, max(corridor.max_deflection_mm * 1.08, 1.0))
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    out = atomic_savefig(path, fig)
    plt.close(fig)
    return out
