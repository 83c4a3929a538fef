"""The house rules the layout depends on: no import cycles, a ground floor, lazy commands.

Imports made inside functions count: a cycle through a function-level import is still a
cycle of dependency.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "pedopt"
GROUND_FLOOR = (
    "pedopt.errors",
    "pedopt.vocab",
    "pedopt.checks",
    "pedopt.fields",
    "pedopt.sim.jitcache",
)


def modules() -> dict[str, Path]:
    out = {}
    for f in PKG.rglob("*.py"):
        parts = list(f.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The pedopt modules ``name`` imports anywhere in its source (functions included)."""
    found = set()
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*up, base] if base else up)
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        for t in targets:
            if t in known and t != name and not name.startswith(t + "."):
                found.add(t)
    return found


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {m: imports(m, f, set(mods)) for m, f in mods.items()}


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for v in g:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles_within_pedopt():
    assert cycles(graph()) == []


def test_the_cycle_check_can_fail():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(g) == [["a", "b", "c"]]


def test_ground_floor_imports_nothing_of_pedopt_but_the_ground_floor():
    g = graph()
    for name in GROUND_FLOOR:
        assert g[name] <= set(GROUND_FLOOR), (name, g[name] - set(GROUND_FLOOR))
    # the errors sit at the very bottom: every other module may raise them
    assert g["pedopt.errors"] == set()


def test_no_domain_module_touches_argparse():
    for name, path in modules().items():
        if name.startswith("pedopt.cli"):
            continue
        tree = ast.parse(path.read_text())
        used = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        assert "argparse" not in used, name


def test_help_imports_neither_pyplot_pandas_nor_the_simulator():
    code = (
        "import sys\nfrom pedopt.cli import build_parser\nbuild_parser()\n"
        "bad = [m for m in ('matplotlib.pyplot', 'pandas', 'pedopt.sim.simulate', 'numba') "
        "if m in sys.modules]\nprint(bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_no_test_reads_the_wall_clock_to_judge_speed():
    """Speed belongs to ``pedopt bench``: a timed assertion fails on a busy machine and hides
    the checks after it. A test may sleep (polling a subprocess) and may hand pedopt a
    fake clock, but it reads no real clock."""
    clocks = {"perf_counter", "monotonic", "time", "process_time", "perf_counter_ns"}
    allowed = {
        # the stopping rules' toy run stands in for a Run, whose session clock it must set
        ("test_stopping.py", "perf_counter"),
    }
    found = []
    for path in sorted(Path(__file__).parent.glob("test_*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "time"
                and node.func.attr in clocks
                and (path.name, node.func.attr) not in allowed
            ):
                found.append(f"{path.name}:{node.lineno} time.{node.func.attr}()")
    assert not found, found


def _reach(g: dict[str, set[str]], start: str) -> set[str]:
    """Every module ``start`` depends on, transitively."""
    seen: set[str] = set()
    todo = [start]
    while todo:
        for dep in g[todo.pop()] - seen:
            seen.add(dep)
            todo.append(dep)
    return seen


def test_the_run_directory_does_not_reach_up_into_the_optimiser():
    """The optimiser writes runs and later stages read them: rundir sits below both, with the
    settings it reads back (run_settings) below it."""
    g = graph()
    assert {m for m in g["pedopt.rundir"] if m.startswith("pedopt.optimise")} == set()
    assert "pedopt.run_settings" in g["pedopt.rundir"]
    above = ("pedopt.optimise", "pedopt.rundir", "pedopt.study", "pedopt.report")
    assert {m for m in _reach(g, "pedopt.run_settings") if m.startswith(above)} == set()


REPORTS = ("pedopt.report", "pedopt.impact.report")
"""The top floor: the HTML reports (a run's, a strike's)."""


def test_the_report_is_the_top_floor():
    """Only commands render a report; an analysis returns its results to them."""
    g = graph()
    importers = {m for m, deps in g.items() if set(REPORTS) & deps} - set(REPORTS)
    assert importers and all(m.startswith("pedopt.cli") for m in importers), importers


def test_each_engine_owns_its_time_loop_and_simulate_only_dispatches():
    """simulate.py prepares a problem and hands it to ``kernel.run`` or ``numpy_engine.run``,
    the same call for both; neither time loop lives in it."""
    import inspect

    from pedopt.sim import kernel, numpy_engine

    assert inspect.signature(kernel.run) == inspect.signature(numpy_engine.run)
    tree = ast.parse((PKG / "sim" / "simulate.py").read_text())
    loops = [
        ast.unparse(node.iter if isinstance(node, ast.For) else node.test)
        for node in ast.walk(tree)
        if isinstance(node, ast.For | ast.While) and "n_steps" in ast.unparse(node)
    ]
    assert loops == [], loops


def test_the_simulator_slots_are_named_once_in_types():
    """Both engines write the energy columns and the work slots by the names of types.py;
    no other module of the simulator defines its own."""
    from pedopt.sim import types

    for i, term in enumerate(types.ENERGY_TERMS):
        assert getattr(types, f"E_{term.upper()}") == i, term
    slots = ("WORK_RAM", "WORK_DAMPING", "WORK_FRICTION", "WORK_SUPPORT", "WORK_SKIN")
    assert sorted(getattr(types, s) for s in slots) == list(range(types.WORK_SIZE))
    for path in (PKG / "sim").glob("*.py"):
        if path.name == "types.py":
            continue
        defined = {
            target.id
            for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.Assign)
            for t in node.targets
            for target in ([t] if isinstance(t, ast.Name) else getattr(t, "elts", []))
            if isinstance(target, ast.Name)
        }
        assert not {n for n in defined if n.startswith(("WORK_", "E_"))}, path.name
