"""The layout of the packages, read from the sources (ast, nothing imported): the master
imports none of this project's FMUs, builds, studies or command line; no module takes a
`_private` name of another; the import graph of cosim and fmu_src has no cycle, imports
inside functions included; every module has a docstring. The checks are run on small
made-up trees too, so that each is seen to fail on the layout it forbids.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("cosim", "fmu_src")
# what cosim.master may not import: the contract and the FMUs, and everything built on it
MASTER_FORBIDDEN = ("fmu_src", "cosim.studies", "cosim.build", "cosim.cli", "cosim.api")


def module_name(root: Path, path: Path) -> str:
    """The dotted name of the module at path under root (a package's __init__: its name)."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def read_modules(root: Path, packages: tuple[str, ...] = PACKAGES) -> dict[str, tuple[Path, ast.Module]]:
    """{module name: (path, syntax tree)} of every .py file of the packages under root."""
    out = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            out[module_name(root, path)] = (path, ast.parse(path.read_text(), str(path)))
    return out


def _absolute(module: str, is_package: bool, level: int, target: str | None) -> str:
    """The absolute name of `from <level dots><target> import ...` in module."""
    if level == 0:
        return target or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[:len(base) - (level - 1)]
    return ".".join([*base, target] if target else base)


def imports(modules: dict[str, tuple[Path, ast.Module]]) -> dict[str, list[tuple[str, str | None, int]]]:
    """For each module, every import of a module of `modules`, anywhere in its file:
    (imported module, name taken from it or None, line)."""
    out: dict[str, list[tuple[str, str | None, int]]] = {}
    for name, (path, tree) in modules.items():
        found = out.setdefault(name, [])
        is_package = path.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name in modules:
                        found.append((alias.name, None, node.lineno))
            elif isinstance(node, ast.ImportFrom):
                source = _absolute(name, is_package, node.level, node.module)
                for alias in node.names:
                    sub = f"{source}.{alias.name}"
                    if sub in modules:  # `from package import module`
                        found.append((sub, None, node.lineno))
                    elif source in modules:
                        found.append((source, alias.name, node.lineno))
    return out


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_imports(modules: dict[str, tuple[Path, ast.Module]]) -> list[str]:
    """Each `from other import _name`, and each `other._name` on a module bound by an
    import, of one module of `modules` from another."""
    bad = []
    for name, found in imports(modules).items():
        for source, taken, line in found:
            if taken is not None and _is_private(taken) and source != name:
                bad.append(f"{name}:{line} imports {taken} from {source}")
    for name, (path, tree) in modules.items():
        bound = {}
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for alias in node.names:
                    if isinstance(node, ast.Import):
                        target = alias.name if alias.asname else None  # `import a.b` binds a
                    else:
                        source = _absolute(name, path.name == "__init__.py", node.level, node.module)
                        target = f"{source}.{alias.name}"
                    if target in modules and target != name:
                        bound[alias.asname or alias.name] = target
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in bound and _is_private(node.attr)):
                bad.append(f"{name}:{node.lineno} uses {node.attr} of {bound[node.value.id]}")
    return bad


def forbidden_imports(modules: dict[str, tuple[Path, ast.Module]], package: str,
                      forbidden: tuple[str, ...]) -> list[str]:
    """Each import, by a module of `package`, of a module in or under one of `forbidden`."""
    def under(module: str, prefix: str) -> bool:
        return module == prefix or module.startswith(prefix + ".")

    return [f"{name}:{line} imports {source}"
            for name, found in imports(modules).items() if under(name, package)
            for source, _, line in found if any(under(source, f) for f in forbidden)]


def import_cycle(modules: dict[str, tuple[Path, ast.Module]]) -> list[str] | None:
    """One cycle of the import graph as [a, b, ..., a], or None when there is none."""
    graph = {name: sorted({source for source, _, _ in found if source != name})
             for name, found in imports(modules).items()}
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in graph.get(node, ()):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def missing_docstrings(modules: dict[str, tuple[Path, ast.Module]]) -> list[str]:
    """The modules without a docstring."""
    return [name for name, (_, tree) in modules.items() if not ast.get_docstring(tree)]


MAX_FUNCTION_LINES = 60  # a function a reader takes in at once: def line to last line


def long_functions(modules: dict[str, tuple[Path, ast.Module]],
                   limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """Each function (or method) longer than `limit` lines, as 'module.name: N lines'."""
    return [f"{name}.{node.name}: {node.end_lineno - node.lineno + 1} lines"
            for name, (_, tree) in modules.items() for node in ast.walk(tree)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > limit]


# --- the project's layout ------------------------------------------------------------------

@pytest.fixture(scope="module")
def project() -> dict[str, tuple[Path, ast.Module]]:
    modules = read_modules(ROOT)
    assert {"cosim.master.loop", "cosim.cli", "fmu_src.contract"} <= set(modules)
    return modules


def test_the_master_imports_no_fmu_build_study_or_command_line(project):
    assert forbidden_imports(project, "cosim.master", MASTER_FORBIDDEN) == []


def test_no_module_imports_a_private_name_of_another(project):
    assert private_imports(project) == []


def test_the_import_graph_has_no_cycle(project):
    assert import_cycle(project) is None


def test_every_module_has_a_docstring(project):
    assert missing_docstrings(project) == []


def test_no_function_is_longer_than_60_lines(project):
    assert long_functions(project) == []


def test_the_length_check_counts_from_def_to_the_last_line(tmp_path):
    body = "".join(f"    x{i} = {i}\n" for i in range(59))
    tree = _tree(tmp_path, {"cosim/__init__.py": DOC,
                            "cosim/a.py": DOC + "def fits():\n" + body,
                            "cosim/b.py": DOC + "def over():\n" + body + "    return x0\n"})
    assert long_functions(tree) == ["cosim.b.over: 61 lines"]


# --- each check fails on the layout it forbids ----------------------------------------------

def _tree(root: Path, files: dict[str, str]) -> dict[str, tuple[Path, ast.Module]]:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return read_modules(root)


DOC = '"""A module."""\n'


def test_the_checks_fail_on_a_bad_layout(tmp_path):
    bad = _tree(tmp_path, {
        "cosim/__init__.py": DOC,
        "cosim/master/__init__.py": DOC,
        "cosim/master/loop.py": DOC + "def f():\n    from ..studies import scenarios\n",
        "cosim/studies/__init__.py": DOC,
        "cosim/studies/scenarios.py": DOC + "from cosim.master.loop import _hidden\n",
        "cosim/studies/plots.py": "from cosim.master import loop\nloop._state\n",
        "fmu_src/__init__.py": DOC,
        "fmu_src/model.py": DOC + "import fmu_src.contract\n",
        "fmu_src/contract.py": DOC + "from . import model\n",
    })
    assert forbidden_imports(bad, "cosim.master", MASTER_FORBIDDEN) == [
        "cosim.master.loop:3 imports cosim.studies.scenarios"]
    assert sorted(private_imports(bad)) == [
        "cosim.studies.plots:2 uses _state of cosim.master.loop",
        "cosim.studies.scenarios:2 imports _hidden from cosim.master.loop"]
    cycle = import_cycle(bad)
    assert cycle is not None and cycle[0] == cycle[-1]
    assert set(cycle) in ({"cosim.master.loop", "cosim.studies.scenarios"},
                          {"fmu_src.model", "fmu_src.contract"})
    assert missing_docstrings(bad) == ["cosim.studies.plots"]


def test_the_checks_pass_a_good_layout(tmp_path):
    good = _tree(tmp_path, {
        "cosim/__init__.py": DOC,
        "cosim/master/__init__.py": DOC,
        "cosim/master/loop.py": DOC + "from .plan import plan_calls\n",
        "cosim/master/plan.py": DOC + "def plan_calls():\n    return _private()\n"
                                      "def _private():\n    return 1\n",
        "cosim/studies/__init__.py": DOC,
        "cosim/studies/scenarios.py": DOC + "from cosim.master import loop\nloop.__name__\n",
        "fmu_src/__init__.py": DOC,
    })
    assert forbidden_imports(good, "cosim.master", MASTER_FORBIDDEN) == []
    assert private_imports(good) == []
    assert import_cycle(good) is None
    assert missing_docstrings(good) == []
