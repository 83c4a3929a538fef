"""Whether the compiled engine still has to be compiled (so the command line can say so).

numba caches the machine code of :mod:`pedopt.sim.kernel` (and of the pieces it
compiles in, ``kernel.PIECES``) on disk; the first
call on a fresh clone compiles it, which takes about 20 s with no output. This
module only looks at numba's cache index; it compiles and runs nothing.
"""

from __future__ import annotations

COMPILE_NOTICE = "compiling the simulator (first run only, about a minute)…"


def _entry_points() -> list:
    """The kernel's jitted functions that get compiled and cached on their own, in the
    driver and in every piece it compiles in."""
    from pedopt.sim import kernel

    if not kernel.available():
        return []
    from numba.core.dispatcher import Dispatcher

    # functions inlined into their callers ("always") have no cache entry of their own
    return [
        f
        for module in (kernel, *kernel.PIECES)
        for f in vars(module).values()
        if isinstance(f, Dispatcher)
        and f.targetoptions.get("inline", "never") == "never"
        and f.__module__ == module.__name__
    ]


def needs_compiling(engine: str = "auto") -> bool:
    """True when simulating with ``engine`` will first compile the kernel.

    Reads the cache index of every cached kernel function: an index that is
    missing, or stale because the kernel's source changed, holds no entry. All of
    them empty means a compile is coming (a helper that one code path never calls
    must not make the notice appear on every run). Returns False for the numpy
    engine, without numba, and when the cache cannot be read (the notice would then
    only be a guess).
    """
    if engine == "numpy":
        return False
    try:
        functions = _entry_points()
        return bool(functions) and all(not f._cache._cache_file._load_index() for f in functions)
    except Exception:  # numba's cache layout is private; never fail a run over a notice
        return False


__all__ = ["COMPILE_NOTICE", "needs_compiling"]
