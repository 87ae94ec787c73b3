"""The import rules of docs/architecture.md, checked on the source with ``ast`` (no imports run).

Every ``import`` / ``from ... import`` of every module under ``solvers/``, ``ppc_opt/``
and ``movebench/`` counts: module level, inside functions, under ``TYPE_CHECKING``,
and any string literal that is exactly a project module's name (``importlib.import_module``,
the command line's lazy table). The rules:

* ``movebench -> ppc_opt -> solvers``: ``solvers`` imports neither ``ppc_opt`` nor
  ``movebench``; ``ppc_opt`` never imports ``movebench``.
* Inside ``movebench`` a module imports only its own subpackage or a lower one, in the
  order of :data:`MOVEBENCH_LAYERS` (two subpackages on one rank do not import each
  other).
* No import cycle between ``movebench`` modules (strongly connected components of the
  module graph).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("solvers", "ppc_opt", "movebench")

#: Rank of each movebench subpackage, top (0) to bottom: an import must go to a larger
#: rank (or stay in its own subpackage). ``movebench`` is the package's own
#: ``__init__`` (it re-exports env names); ``jsonsafe`` is the plain-JSON helper
#: everything shares.
MOVEBENCH_LAYERS: dict[str, int] = {
    "movebench.cli": 0,
    "movebench.reporting": 1,
    "movebench.evaluation": 2,
    "movebench.export": 2,
    "movebench.wrappers": 3,
    "movebench.policies": 4,
    "movebench.experts": 5,
    "movebench": 6,
    "movebench.envs": 7,
    "movebench.robot": 8,
    "movebench.jsonsafe": 9,
}

#: Which top-level packages each one may import.
ALLOWED_PACKAGES: dict[str, set[str]] = {
    "solvers": {"solvers"},
    "ppc_opt": {"ppc_opt", "solvers"},
    "movebench": {"movebench", "ppc_opt", "solvers"},
}


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    """Every module of the three packages: dotted name -> file."""
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _resolve(name: str, modules: set[str]) -> str | None:
    """The longest prefix of ``name`` that is a project module (None: not ours)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        cand = ".".join(parts[:n])
        if cand in modules:
            return cand
    return None


def imports_of(path: Path, name: str, modules: set[str]) -> set[str]:
    """Project modules ``path`` (module ``name``) imports, anywhere in the file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".") if is_pkg else name.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            # ``from pkg import sub`` imports the submodule pkg.sub when there is one
            targets = [f"{base}.{a.name}" for a in node.names] + [base]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in modules:
            targets = [node.value]  # a module imported by name: importlib.import_module, a lazy table
        if isinstance(node, ast.ImportFrom):
            resolved = {_resolve(t, modules) for t in targets[:-1]} | {_resolve(targets[-1], modules)}
            # keep the most specific module each alias names
            resolved = {r for r in resolved if r is not None}
            specific = {r for r in resolved if not any(o != r and o.startswith(r + ".") for o in resolved)}
            found |= specific
        else:
            found |= {r for r in (_resolve(t, modules) for t in targets) if r is not None}
    found.discard(name)
    return found


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports."""
    mods = project_modules()
    names = set(mods)
    return {name: imports_of(path, name, names) for name, path in mods.items()}


def layer_of(module: str) -> str:
    """The subpackage key of :data:`MOVEBENCH_LAYERS` a movebench module belongs to."""
    parts = module.split(".")
    key = ".".join(parts[:2])
    if key in MOVEBENCH_LAYERS:
        return key
    if module == "movebench":
        return "movebench"
    raise KeyError(f"{module}: no layer in MOVEBENCH_LAYERS; add its subpackage to docs/architecture.md and here")


def violations(graph: dict[str, set[str]]) -> list[str]:
    """Every edge of ``graph`` that breaks a package or layer rule, as readable lines."""
    out = []
    for src, targets in sorted(graph.items()):
        src_pkg = src.split(".")[0]
        for dst in sorted(targets):
            dst_pkg = dst.split(".")[0]
            if dst_pkg not in ALLOWED_PACKAGES[src_pkg]:
                out.append(f"{src} -> {dst}: {src_pkg} must not import {dst_pkg}")
                continue
            if src_pkg == dst_pkg == "movebench":
                a, b = layer_of(src), layer_of(dst)
                if a != b and MOVEBENCH_LAYERS[a] >= MOVEBENCH_LAYERS[b]:
                    out.append(f"{src} -> {dst}: layer {a} (rank {MOVEBENCH_LAYERS[a]}) must not import "
                               f"{b} (rank {MOVEBENCH_LAYERS[b]})")
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    nodes = set(graph) | {d for ds in graph.values() for d in ds}
    for root in sorted(nodes):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.get(root, ()))))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, it = work[-1]
            for nxt in it:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph.get(nxt, ())))))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == node:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph()


def test_the_graph_is_read(graph):
    # the parser sees module-level, function-level and importlib imports
    assert "movebench.evaluation.executors" in graph["movebench.evaluation.runner"]
    assert "movebench.policies.bc" in graph["movebench.evaluation.worker"]  # function-level (torch)
    assert "movebench.envs.pick_moving" in graph["movebench.envs"]  # importlib.import_module
    assert "movebench.cli.eval" in graph["movebench.cli.main"]
    assert "ppc_opt" in graph["movebench.wrappers.ppc_adapter"]
    assert len(graph) > 80


def test_dependencies_point_one_way(graph):
    assert violations(graph) == []


def test_every_movebench_module_has_a_layer(graph):
    for module in graph:
        if module.startswith("movebench"):
            layer_of(module)


def test_no_import_cycles(graph):
    movebench_only = {m: {d for d in ds if d.startswith("movebench")} for m, ds in graph.items()
                      if m.startswith("movebench")}
    assert cycles(movebench_only) == []


def test_executors_depend_on_the_worker_not_the_runner(graph):
    assert "movebench.evaluation.worker" in graph["movebench.evaluation.executors"]
    assert "movebench.evaluation.runner" not in graph["movebench.evaluation.executors"]


# ------------------------------------------------------------- the check can fail

def test_a_violating_graph_is_reported():
    fake = {
        "solvers.osqp_": {"ppc_opt.config"},
        "ppc_opt.wrapper": {"movebench.wrappers.base"},
        "movebench.robot.agent": {"movebench.envs.pick_moving"},
        "movebench.evaluation.results": {"movebench.export.lerobot_v3"},
        "movebench.envs.pick_moving": {"movebench.robot.agent", "movebench.envs.motion"},
    }
    assert violations(fake) == [
        "movebench.evaluation.results -> movebench.export.lerobot_v3: layer movebench.evaluation (rank 2) "
        "must not import movebench.export (rank 2)",
        "movebench.robot.agent -> movebench.envs.pick_moving: layer movebench.robot (rank 8) must not import "
        "movebench.envs (rank 7)",
        "ppc_opt.wrapper -> movebench.wrappers.base: ppc_opt must not import movebench",
        "solvers.osqp_ -> ppc_opt.config: solvers must not import ppc_opt",
    ]


def test_a_cycle_is_found():
    fake = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e"}, "f": {"d"}}
    assert cycles(fake) == [["a", "b", "c"]]


def test_the_parser_sees_every_kind_of_import(tmp_path):
    pkg = tmp_path / "movebench"
    (pkg / "robot").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "robot" / "__init__.py").write_text("")
    (pkg / "robot" / "agent.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from movebench.cli import main\n"
        "def f():\n    from ..reporting import report\n    import importlib\n"
        "    importlib.import_module('movebench.evaluation.runner')\n")
    for m in ("cli/__init__.py", "cli/main.py", "reporting/__init__.py", "reporting/report.py",
              "evaluation/__init__.py", "evaluation/runner.py"):
        (pkg / m).parent.mkdir(exist_ok=True)
        (pkg / m).write_text("")
    names = {module_name(p, tmp_path) for p in pkg.rglob("*.py")}
    found = imports_of(pkg / "robot" / "agent.py", "movebench.robot.agent", names)
    assert found == {"movebench.cli.main", "movebench.reporting.report", "movebench.evaluation.runner"}
    assert len(violations({"movebench.robot.agent": found})) == 3


# ------------------------------------------------------------- the docs say the same

def _tree_block(path: Path, heading: str) -> str:
    """The first fenced block after ``heading`` in ``path``."""
    text = path.read_text()
    after = text[text.index(heading):]
    start = after.index("```") + 3
    return after[start:after.index("```", start)]


def test_the_documented_tree_names_every_module_and_subpackage():
    arch = _tree_block(ROOT / "docs" / "architecture.md", "## The `movebench` tree")
    readme = _tree_block(ROOT / "README.md", "## Layout")
    for p in sorted((ROOT / "movebench").rglob("*.py")):
        if p.name in ("__init__.py", "__main__.py"):
            continue
        assert p.name in arch, f"docs/architecture.md's tree does not list {p.relative_to(ROOT)}"
    for layer in MOVEBENCH_LAYERS:
        sub = layer.removeprefix("movebench").lstrip(".")
        if sub and sub != "jsonsafe":
            assert f"{sub}/" in readme and f"{sub}/" in arch, f"{sub}/ is missing from a documented tree"
    subpackages = {p.parent.name for p in (ROOT / "movebench").glob("*/__init__.py")}
    assert subpackages == {k.split(".")[1] for k in MOVEBENCH_LAYERS if k.count(".") == 1} - {"jsonsafe"}
