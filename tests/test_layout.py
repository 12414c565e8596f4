"""The package layout stays true: every import arrow points down, and no import cycle.

Layers, top to bottom (docs/design.md, "Layout"): ``app`` (the ``safenav``
command and the launcher) may import everything; ``sim`` (the simulator and
experiments) imports ``robot``, ``services``, ``safenav``; ``services`` (the
offloaded services) and ``robot`` (the onboard nodes) import only ``safenav``;
``safenav`` (the core) imports none of them; the bag tool's modules (``app.replay.core``,
``scancheck``, ``recorded``, ``figure``) import only ``robot``, ``safenav`` and each other.
Every import counts — at module
level, inside functions, under ``TYPE_CHECKING`` — and no two product modules
may import each other, directly or around a cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("safenav", "robot", "services", "sim", "app")
#: What each top-level package may import (besides itself).
ALLOWED: dict[str, set[str]] = {
    "safenav": set(),
    "robot": {"safenav"},
    "services": {"safenav"},
    "sim": {"safenav", "robot", "services"},
    "app": {"safenav", "robot", "services", "sim"},
}
#: Modules held to less than their package may import (module prefixes): the bag tool's
#: replay and figure stand on the filter and the core alone — no simulator, no service,
#: no launcher (its command line, ``app.replay.cli``, may resolve shipped scenarios).
NARROWER: dict[str, tuple[str, ...]] = {
    "app.replay.core": ("safenav", "robot", "app.replay.scancheck"),
    "app.replay.scancheck": ("safenav", "robot"),
    "app.replay.figure": ("safenav", "robot", "app.replay.core"),
    "app.replay.sources": ("safenav", "robot", "app.replay.core"),
    "app.replay.score": ("safenav", "robot", "app.replay.core", "app.replay.sources"),
    "app.replay.source_figure": ("safenav", "robot", "app.replay.core", "app.replay.sources"),
    "app.replay.recorded": ("safenav", "robot", "app.replay.core"),
}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = f.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            mods[name] = f
    return mods


MODULES = _modules()


def _target(name: str) -> str | None:
    """The product module an imported name lives in (the longest module prefix)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in MODULES:
            return cand
    return None


def _imported_names(module: str, path: Path) -> set[str]:
    """Every name ``module`` imports (absolute, dotted), wherever the import statement stands."""
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = module.split(".") if is_pkg else module.split(".")[:-1]
                pkg = pkg[: len(pkg) - (node.level - 1)]
                base = ".".join([*pkg, base] if base else pkg)
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        out.update(names)
    return out


def _imports(module: str, path: Path) -> set[str]:
    """Every product module ``module`` imports, wherever the import statement stands."""
    targets = (_target(n) for n in _imported_names(module, path))
    return {t for t in targets if t is not None and t != module}


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def test_the_checker_sees_the_product() -> None:
    assert len(MODULES) > 80
    assert "safenav.messages" in GRAPH["robot.safety_filter.node"]  # it does read imports


@pytest.mark.parametrize("pkg", PACKAGES)
def test_every_import_points_down(pkg: str) -> None:
    wrong = sorted(
        (m, t)
        for m, targets in GRAPH.items()
        if m.split(".")[0] == pkg
        for t in targets
        if t.split(".")[0] != pkg and t.split(".")[0] not in ALLOWED[pkg]
    )
    assert not wrong, "\n".join(f"{m} imports {t}" for m, t in wrong)


@pytest.mark.parametrize("module", sorted(NARROWER))
def test_a_narrower_module_imports_only_what_it_is_allowed(module: str) -> None:
    assert module in GRAPH, module  # it exists where the table says
    allowed = NARROWER[module]
    wrong = sorted(
        t for t in GRAPH[module] if not any(t == a or t.startswith(f"{a}.") for a in allowed)
    )
    assert not wrong, f"{module} imports {', '.join(wrong)}"


def test_no_import_cycle_among_product_modules() -> None:
    # Tarjan's strongly connected components: any component of more than one module
    # is a cycle.
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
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
                cycles.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert not cycles, cycles


#: What the product never imports: the test oracles, the benchmarks and the tests (none of
#: them is in the wheel), and scipy.optimize (only the oracle solves with it).
OUTSIDE = ("oracle", "benchmarks", "tests", "scipy.optimize")


def test_the_product_imports_no_oracle_benchmark_test_or_scipy_optimize() -> None:
    wrong = sorted(
        (m, n)
        for m, p in MODULES.items()
        for n in _imported_names(m, p)
        if any(n == o or n.startswith(f"{o}.") for o in OUTSIDE)
    )
    assert not wrong, "\n".join(f"{m} imports {n}" for m, n in wrong)
    assert "oracle.safety_filter" not in MODULES  # the oracle is outside the product
