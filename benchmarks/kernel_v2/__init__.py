"""The compiled engine of numerics version 2, frozen for ``pedopt bench``'s same-run ratios.

``pedopt/sim/kernel*.py`` as of commit 23cd63c: the semi-implicit Euler step at dt = 1e-5 s,
the kernel issue 14 made (the same numbers, to the last bit, as the kernel before it).
``pedopt bench`` runs it right after :mod:`pedopt.sim.kernel` on the same prepared problem,
at its own 1e-5 s step, so the current kernel's speed-up is a ratio measured in the same run
on the same machine, and its moment curve can be compared with this one's.

It lives in the repository, not in the shipped package; :mod:`pedopt.bench` imports it by
path. Do not edit its arithmetic: the copy changed only its imports of its own modules
(relative here) and its numba cache guards (which name their sources, below). It still
compiles the force laws of :mod:`pedopt.sim.forces` and the constants of
:mod:`pedopt.sim.types`, which may gain functions but keep the ones used here.
"""

from __future__ import annotations

from pathlib import Path

from pedopt.sim import forces, types

SOURCES = sorted(str(p) for p in Path(__file__).parent.glob("*.py"))
SOURCES += [forces.__file__, types.__file__]
"""The files numba compiles into each module here. The cache guard finds a module's pedopt
imports only under ``pedopt/`` (pedopt.sim.jitcache), so outside it they are named."""
