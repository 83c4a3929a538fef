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
