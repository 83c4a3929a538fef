"""What every piece of the compiled engine shares: numba's options, the lanes, the laws.

The engine is split by subject: :mod:`pedopt.sim.kernel` (the driver: one block of
designs through its time loop, and :func:`~pedopt.sim.kernel.run`),
:mod:`pedopt.sim.kernel_contact` (facets against the noses, the skin's grip),
:mod:`pedopt.sim.kernel_chain` (kinematics, mass matrix, restraints, the solve) and
:mod:`pedopt.sim.kernel_supports` (the two rollers). The step's pieces are compiled with
``inline="always"``: numba pastes them into the driver's block before typing it, so the
block compiles to the code it was as one function (same arithmetic in the same order,
the lane count still a compile-time constant for one design). A pasted piece calls no
compiled function of its own (the facet passes are called from the block): an array it
takes is a new reference, and one kept alive across a call costs a reference count a step.

numba compiles the force laws of :mod:`pedopt.sim.forces` from the same source the numpy
engine uses (piecewise-linear tables through their segment functions). Without numba the
decorators leave the functions as plain Python, never run (the numpy engine is used).
"""

from __future__ import annotations

try:  # numba is a core dependency; the numpy engine still works without it
    import numba
except ImportError:  # pragma: no cover - exercised only on broken installs
    numba = None

from pedopt.sim import forces
from pedopt.sim.jitcache import ensure_fresh_cache

LANES = 16  # designs per block (four AVX2 registers of doubles per lane loop)
LANE_TOKEN = (0,) * LANES  # its length tells numba the lane count at compile time

# numba's cache sees edits to this file only; drop it when a module it imports changed
ensure_fresh_cache(__file__)


def available() -> bool:
    """True when the compiled engine can be used."""
    return numba is not None


def _plain(func):
    return func


if numba is not None:
    # numpy error model: a division by zero gives inf/NaN (caught by the divergence
    # checks) instead of a per-division Python exception check
    _options = dict(cache=True, error_model="numpy")
    # entry points, called from Python; the block releases the GIL for the thread pool
    _entry = numba.njit(**_options)
    _entry_nogil = numba.njit(**_options, nogil=True)
    # called only from compiled code: no Python or C entry points to build
    _jit = numba.njit(**_options, no_cpython_wrapper=True, no_cfunc_wrapper=True)
    # a piece of the step, pasted into the block by numba (never compiled on its own)
    _inline = numba.njit(
        error_model="numpy", inline="always", no_cpython_wrapper=True, no_cfunc_wrapper=True
    )
else:  # pragma: no cover - exercised only on broken installs
    _entry = _entry_nogil = _jit = _inline = _plain

# the laws of forces.py compiled for scalars; small, so LLVM inlines them where called
_segment = _jit(forces.pwl_segment)
_extension = _jit(forces.pwl_extension)
_energy_segment = _jit(forces.pwl_energy_segment)
_energy_extension = _jit(forces.pwl_energy_extension)
_damping_torque = _jit(forces.damping_torque)
_damping_slope = _jit(forces.damping_slope)
_contact_normal = _jit(forces.contact_normal_force)
_friction = _jit(forces.friction_force)
_support_normal = _jit(forces.support_normal_force)
_support_energy = _jit(forces.support_elastic_energy)
_axial_force = _jit(forces.axial_spring_force)
_axial_energy = _jit(forces.axial_spring_energy)
