"""A stale compiled kernel is impossible: numba's cache follows every source the kernel compiles.

numba's ``cache=True`` only notices edits to the file defining the jitted function.
The toy module below reproduces the kernel's situation (a cached function that
inlines a ``register_jitable`` law from another file) in fresh interpreters:
unguarded, an edit to the law keeps running the old machine code; guarded by
:func:`ensure_fresh_cache`, the new law runs and an unchanged source keeps the
cache. The real kernel is checked for the same guard, wired to every pedopt
module it imports, without compiling it.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import pedopt
from pedopt.sim import forces, kernel, types
from pedopt.sim.jitcache import cache_dirs, ensure_fresh_cache, imported_pedopt_sources

LAW = """
from numba.extending import register_jitable


@register_jitable
def law(x):
    return FACTOR * x
"""

KERNEL = """
import os
from pathlib import Path

import numba

from law import law

if os.environ["TOY_GUARD"] == "1":
    from pedopt.sim.jitcache import ensure_fresh_cache

    ensure_fresh_cache(__file__, [Path(__file__).with_name("law.py")])


@numba.njit(cache=True)
def run(x):
    return law(x)
"""

RUN = """
import json
import kern

value = kern.run(1.5)
stats = kern.run.stats
print(json.dumps({
    "value": value,
    "hits": sum(stats.cache_hits.values()),
    "misses": sum(stats.cache_misses.values()),
    "cache_path": stats.cache_path,
}))
"""


def _toy(directory: Path, factor: float) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "law.py").write_text(LAW.replace("FACTOR", repr(factor)))
    (directory / "kern.py").write_text(KERNEL)
    (directory / "run.py").write_text(RUN)


def _run_toy(directory: Path, guard: bool, cache_dir: Path | None) -> dict:
    env = dict(os.environ)
    env.pop("NUMBA_CACHE_DIR", None)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(cache_dir)
    env["TOY_GUARD"] = "1" if guard else "0"
    # the toy imports pedopt.sim.jitcache from this checkout
    env["PYTHONPATH"] = os.pathsep.join([str(Path(pedopt.__file__).parents[1]), str(directory)])
    out = subprocess.run(
        [sys.executable, "run.py"],
        cwd=directory,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("where", ["NUMBA_CACHE_DIR", "__pycache__"])
def test_edited_inlined_law_runs_in_a_fresh_interpreter(tmp_path, where):
    cache = tmp_path / "numba-cache" if where == "NUMBA_CACHE_DIR" else None
    toy = tmp_path / "guarded"
    _toy(toy, 2.0)
    first = _run_toy(toy, True, cache)
    assert first["value"] == 3.0 and first["misses"] == 1
    # the stamp sits where numba really caches this module
    assert (Path(first["cache_path"]) / "kern.sources.sha256").is_file()

    again = _run_toy(toy, True, cache)
    assert again == {**first, "hits": 1, "misses": 0}  # unchanged sources: no recompile

    (toy / "law.py").write_text(LAW.replace("FACTOR", "5.0"))
    edited = _run_toy(toy, True, cache)
    assert edited["value"] == 7.5, "the cached kernel kept the old force law"
    assert edited["misses"] == 1

    after = _run_toy(toy, True, cache)
    assert after["value"] == 7.5 and after["hits"] == 1 and after["misses"] == 0


def test_without_the_guard_numba_keeps_the_old_law(tmp_path):
    """The control: the same edit, unguarded, is the silent wrong-physics hazard."""
    cache = tmp_path / "numba-cache"
    toy = tmp_path / "unguarded"
    _toy(toy, 2.0)
    assert _run_toy(toy, False, cache)["value"] == 3.0
    (toy / "law.py").write_text(LAW.replace("FACTOR", "5.0"))
    stale = _run_toy(toy, False, cache)
    assert stale["value"] == 3.0 and stale["hits"] == 1, (
        "numba now notices edits to inlined functions itself; the guard may be redundant"
    )


def test_cache_dirs_match_numba_with_a_user_cache_dir(tmp_path, monkeypatch):
    cache = tmp_path / "numba-cache"
    toy = tmp_path / "toy"
    _toy(toy, 2.0)
    reported = _run_toy(toy, True, cache)["cache_path"]
    import numba.core.config

    monkeypatch.setattr(numba.core.config, "CACHE_DIR", str(cache))
    assert cache_dirs(toy / "kern.py")[0] == Path(reported)


def test_stale_files_are_deleted_and_unrelated_files_kept(tmp_path):
    src = tmp_path / "mod.py"
    dep = tmp_path / "dep.py"
    src.write_text("x = 1\n")
    dep.write_text("y = 1\n")
    pycache = tmp_path / "__pycache__"
    pycache.mkdir()
    assert ensure_fresh_cache(src, [dep]) is False  # nothing cached yet
    planted = [pycache / "mod.f-3.py311.nbi", pycache / "mod.f-3.py311.1.nbc"]
    other = pycache / "other.g-1.py311.nbi"
    for f in [*planted, other]:
        f.write_text("cached")
    assert ensure_fresh_cache(src, [dep]) is False  # same sources: keep
    assert all(f.exists() for f in planted)
    dep.write_text("y = 2\n")
    assert ensure_fresh_cache(src, [dep]) is True
    assert not any(f.exists() for f in planted) and other.exists()
    assert ensure_fresh_cache(src, [dep]) is False


# ------------------------------------------------------------------ the real kernel

KERNEL_MODULES = (kernel, *kernel.PIECES)


def _guard_call(module) -> ast.Call:
    tree = ast.parse(Path(module.__file__).read_text())
    calls = [
        node.value
        for node in tree.body
        if isinstance(node, ast.Expr)
        and isinstance(node.value, ast.Call)
        and getattr(node.value.func, "id", None) == "ensure_fresh_cache"
    ]
    assert len(calls) == 1, f"{module.__name__} must call ensure_fresh_cache once at module level"
    return calls[0]


def test_every_kernel_file_is_the_driver_or_one_of_its_pieces():
    """A kernel*.py file the driver does not list would be compiled without a guard check."""
    sim = Path(kernel.__file__).parent
    assert {Path(m.__file__).resolve() for m in KERNEL_MODULES} == {
        p.resolve() for p in sim.glob("kernel*.py")
    }


@pytest.mark.parametrize("module", KERNEL_MODULES, ids=lambda m: m.__name__)
def test_each_kernel_module_guards_its_cache_before_anything_is_compiled(module):
    source = Path(module.__file__).read_text()
    call = _guard_call(module)
    assert isinstance(call.args[0], ast.Name) and call.args[0].id == "__file__"
    if len(call.args) > 1:
        pytest.fail(f"{module.__name__} lists its sources by hand; the default finds them all")
    # the first jitted definition: a decorator, or the jit options themselves
    first_jit = min(
        i
        for i, line in enumerate(source.splitlines(), 1)
        if line.lstrip().startswith("@") or "njit(" in line
    )
    assert call.lineno < first_jit


def test_kernel_guard_covers_every_pedopt_module_it_imports():
    call = _guard_call(kernel)
    covered = set(imported_pedopt_sources(kernel.__file__))
    if len(call.args) > 1:
        pytest.fail("kernel.py lists its sources by hand; the default discovers all of them")
    assert {Path(forces.__file__).resolve(), Path(types.__file__).resolve()} <= covered
    # the pieces pasted into the block are hashed with the driver
    assert {Path(m.__file__).resolve() for m in kernel.PIECES} <= covered
    # every pedopt module kernel.py imports, wherever the import is, is hashed
    root = Path(pedopt.__file__).parent
    for node in ast.walk(ast.parse(Path(kernel.__file__).read_text())):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("pedopt"):
            names = [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.startswith("pedopt")]
        else:
            continue
        for name in names:
            parts = name.split(".")[1:]
            module = root.joinpath(*parts).with_suffix(".py")
            package = root.joinpath(*parts[:-1]).with_suffix(".py")
            target = module if module.is_file() else package
            assert target.resolve() in covered, name


def _import_kernel_copy(package_root: Path, cache: Path) -> str:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(package_root))
    code = (
        "import pedopt.sim.kernel as k\n"
        "from pedopt.sim.jitcache import cache_dirs\n"
        f"assert k.__file__.startswith({str(package_root)!r}), k.__file__\n"
        "print(cache_dirs(k.__file__)[0])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=package_root,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip().splitlines()[-1]


STEMS = tuple(Path(m.__file__).stem for m in KERNEL_MODULES)


def test_importing_the_kernel_drops_its_cache_after_an_edit_to_any_source(tmp_path):
    """Without compiling: cache files planted where numba keeps them, for the driver and each
    piece, survive an unchanged import and an unrelated edit. After an edit to forces.py,
    types.py or any kernel module, the driver's are gone (its block pastes every piece in),
    and so are those of every module that imports the edited one."""
    root = tmp_path / "pkg"
    shutil.copytree(
        Path(pedopt.__file__).parent, root / "pedopt", ignore=shutil.ignore_patterns("__pycache__")
    )
    cache = tmp_path / "numba-cache"
    where = Path(_import_kernel_copy(root, cache))
    for stem in STEMS:
        assert (where / f"{stem}.sources.sha256").is_file(), stem

    def plant() -> dict[str, list[Path]]:
        files = {
            stem: [where / f"{stem}._f-99.py311.nbi", where / f"{stem}._f-99.py311.1.nbc"]
            for stem in STEMS
        }
        for f in (f for group in files.values() for f in group):
            f.write_text("compiled from the old sources")
        return files

    def kept(files: dict[str, list[Path]]) -> set[str]:
        return {stem for stem, group in files.items() if all(f.exists() for f in group)}

    planted = plant()
    _import_kernel_copy(root, cache)
    assert kept(planted) == set(STEMS), "an unchanged kernel must keep its cache"
    report = root / "pedopt" / "report.py"
    report.write_text(report.read_text() + "\n# unrelated edit\n")
    _import_kernel_copy(root, cache)
    assert kept(planted) == set(STEMS), "a module the kernel does not compile changed"

    sim = root / "pedopt" / "sim"
    sources = {
        stem: {p.resolve() for p in imported_pedopt_sources(sim / f"{stem}.py")} for stem in STEMS
    }
    for edited in ("forces.py", "types.py", *(f"{stem}.py" for stem in STEMS)):
        dropped = {
            stem
            for stem in STEMS
            if f"{stem}.py" == edited or (sim / edited).resolve() in sources[stem]
        }
        assert "kernel" in dropped, edited
        planted = plant()
        text = (sim / edited).read_text()
        (sim / edited).write_text(text + "\n# a changed law\n")
        _import_kernel_copy(root, cache)
        assert kept(planted) == set(STEMS) - dropped, f"stale kernel cache after editing {edited}"
