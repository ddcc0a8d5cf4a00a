"""The layers of ``cosim/`` import downwards only: no import circle anywhere, the sweep and
the bench never import the command line, the System imports nothing from the sweep, and
``import cosim`` stays light (no matplotlib, fmpy or numpy until something needs them).

The imports are read statically (``ast``) from every module of ``cosim/``: top-level,
function-level and conditional imports, absolute and relative, ``from . import x`` of a
submodule included."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "cosim"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(name: str, package: str, level: int) -> str:
    if level == 0:
        return name
    base = package.split(".")
    base = base[: len(base) - level + 1]
    return ".".join(base + ([name] if name else []))


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The cosim modules that module ``name`` imports anywhere in its text."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    out: set[str] = set()

    def add(target: str) -> None:
        # "cosim.sweep.design" also runs "cosim.sweep" (its package __init__) first
        parts = target.split(".")
        for i in range(1, len(parts) + 1):
            t = ".".join(parts[:i])
            if t in known and t != name:
                out.add(t)

    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "cosim":
                    add(a.name)
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(node.module or "", package, node.level)
            if target.split(".")[0] != "cosim":
                continue
            add(target)
            for a in node.names:          # from . import sweep: a submodule
                if f"{target}.{a.name}" in known:
                    add(f"{target}.{a.name}")
    return out


def import_graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {n: imports_of(n, p, known) for n, p in mods.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (a list of modules, the first repeated at the end), or None.

    A package imports its own submodules (its ``__init__`` re-exports them) and each submodule
    runs its package's ``__init__`` first; that pair is Python's package mechanism, not a
    circle, so the edge submodule -> its own package is not followed."""
    WHITE, GREY, BLACK = 0, 1, 2
    colour = {n: WHITE for n in graph}
    stack: list[str] = []

    def edges(n: str):
        for m in sorted(graph[n]):
            if n.startswith(m + "."):      # a submodule's implicit import of its package
                continue
            yield m

    def visit(n: str):
        colour[n] = GREY
        stack.append(n)
        for m in edges(n):
            if colour[m] == GREY:
                return stack[stack.index(m):] + [m]
            if colour[m] == WHITE:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        colour[n] = BLACK
        return None

    for n in sorted(graph):
        if colour[n] == WHITE:
            found = visit(n)
            if found:
                return found
    return None


def test_the_walker_sees_every_kind_of_import(tmp_path):
    """A planted circle through a function-level relative import is found (the walker itself)."""
    graph = import_graph()
    assert "cosim.system" in graph["cosim.master"]
    assert find_cycle({"cosim.a": {"cosim.b"}, "cosim.b": {"cosim.c"}, "cosim.c": {"cosim.a"}}) == \
        ["cosim.a", "cosim.b", "cosim.c", "cosim.a"]
    src = tmp_path / "cosim"
    (src / "sub").mkdir(parents=True)
    (src / "__init__.py").write_text("")
    (src / "low.py").write_text("def f():\n    from .sub import high\n")
    (src / "sub" / "__init__.py").write_text("")
    (src / "sub" / "high.py").write_text("from .. import low\n")
    known = {"cosim", "cosim.low", "cosim.sub", "cosim.sub.high"}
    g = {}
    for n, rel in (("cosim", "__init__.py"), ("cosim.low", "low.py"), ("cosim.sub", "sub/__init__.py"),
                   ("cosim.sub.high", "sub/high.py")):
        g[n] = imports_of(n, src / rel, known)
    assert g["cosim.low"] == {"cosim", "cosim.sub", "cosim.sub.high"}   # a package runs its parents first
    assert find_cycle(g) == ["cosim.low", "cosim.sub.high", "cosim.low"]


def test_no_import_circle_in_cosim():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


@pytest.mark.parametrize("package", ["cosim.sweep", "cosim.bench"])
def test_sweep_and_bench_do_not_import_the_command_line(package):
    graph = import_graph()
    offenders = sorted(n for n, deps in graph.items()
                       if (n == package or n.startswith(package + ".")) and "cosim.cli" in deps)
    assert offenders == []


def test_the_system_layer_imports_nothing_of_the_sweep():
    graph = import_graph()
    for layer in ("cosim.system", "cosim.errors", "cosim.signals"):
        assert not {d for d in graph[layer] if d.startswith("cosim.sweep") or d.startswith("cosim.bench")
                    or d in ("cosim.cli", "cosim.api")}, layer


def test_import_cosim_is_light():
    """``import cosim`` and ``cosim.__version__`` load no plotting, FMI or numeric library;
    ``cosim --version`` (which builds every subcommand's parser) no plotting or FMI one."""
    code = ("import sys, cosim; v = cosim.__version__; "
            "print(','.join(m for m in ('matplotlib', 'fmpy', 'numpy', 'cosim.api', 'cosim.master') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == ""
    code = ("import sys\nfrom cosim.cli import main\ntry:\n    main(['--version'])\nexcept SystemExit:\n    pass\n"
            "print(','.join(m for m in ('matplotlib', 'fmpy', 'cosim.api', 'cosim.master') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    lines = out.stdout.splitlines()
    assert lines[0].startswith("cosim ") and lines[1:] == [""]
