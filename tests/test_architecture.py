"""The package's layers: imports flow one way (core < sim < perception|posture < experiment < apps < cli), no cycles."""

import ast
from pathlib import Path

import pytest

import mirror_imitation

ROOT = Path(mirror_imitation.__file__).parent
LAYERS = {
    "mirror_imitation": 0,
    "mirror_imitation.registry": 0,
    "mirror_imitation.knobs": 0,
    "mirror_imitation.fileio": 0,
    "mirror_imitation.core": 0,
    "mirror_imitation.sim": 1,
    "mirror_imitation.perception": 2,
    "mirror_imitation.posture": 2,
    "mirror_imitation.figures": 2,
    "mirror_imitation.experiment": 3,
    "mirror_imitation.apps": 4,
    "mirror_imitation.cli": 5,
}
"""The layer of each top-level part; a module may import only its own layer and the ones below."""


def _module_name(path: Path) -> str:
    parts = ["mirror_imitation", *path.relative_to(ROOT).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> int:
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in LAYERS:
            return LAYERS[".".join(parts[:n])]
    raise KeyError(f"{module} is in no layer: add its top-level part to LAYERS in {__file__}")


def _imports(path: Path, module: str) -> set[str]:
    """Every mirror_imitation module ``path`` imports (at the top or inside functions), registry targets included."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                candidate = f"{base}.{alias.name}"
                found.add(candidate if (ROOT.parent / (candidate.replace(".", "/") + ".py")).is_file() else base)
        elif (
            isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and node.value.startswith("mirror_imitation.")
        ):
            found.add(node.value.partition(":")[0])
    return {m for m in found if m == "mirror_imitation" or m.startswith("mirror_imitation.")}


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in sorted(ROOT.rglob("*.py")):
        module = _module_name(path)
        graph[module] = {d for d in _imports(path, module) if d != module}
    return graph


GRAPH = _graph()


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_only_flow_down(module: str) -> None:
    upward = sorted(d for d in GRAPH[module] if _layer(d) > _layer(module))
    assert not upward, f"{module} (layer {_layer(module)}) imports from a higher layer: {upward}"


def test_no_import_cycles() -> None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(GRAPH.get(node, ())):
            if state.get(dep) == 1:
                cycle = stack[stack.index(dep) :] + [dep]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep)
        stack.pop()
        state[node] = 2

    for module in sorted(GRAPH):
        if module not in state:
            visit(module)


def test_the_checker_sees_a_cycle_and_an_upward_import(tmp_path: Path) -> None:
    """The walk must find what it is there to find: a lazy import inside a function and a registry target."""
    src = tmp_path / "m.py"
    src.write_text(
        "def f():\n    from mirror_imitation.apps.run.batch import run_experiment\nX = 'mirror_imitation.cli:main'\n"
    )
    assert {"mirror_imitation.apps.run.batch", "mirror_imitation.cli"} <= _imports(src, "mirror_imitation.core.m")
    assert _layer("mirror_imitation.apps.run.batch") > _layer("mirror_imitation.core.m")
    perception = ROOT / "perception"
    (tmp_path / "vit.py").write_text("from mirror_imitation.perception import as_image_batch\n")
    assert "mirror_imitation.perception" in _imports(tmp_path / "vit.py", "mirror_imitation.perception.vit")
    assert "mirror_imitation.perception.images" in _imports(perception / "__init__.py", "mirror_imitation.perception")


def test_the_package_checks_with_errors_not_asserts() -> None:
    """``python -O`` drops asserts, and an AssertionError tells a user nothing: every check raises an error."""
    found = [
        f"{path.relative_to(ROOT)}:{node.lineno}"
        for path in sorted(ROOT.rglob("*.py"))
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
        if isinstance(node, ast.Assert)
    ]
    assert not found, f"asserts in the package (raise an error that says what to fix instead): {found}"


def test_the_knobs_use_only_the_standard_library() -> None:
    import sys

    tree = ast.parse((ROOT / "knobs.py").read_text(encoding="utf-8"))
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    outside = sorted(n for n in names if n.split(".")[0] not in sys.stdlib_module_names)
    assert outside == [], f"knobs.py is the ground floor of every layer; it imports {outside}"


def test_test_files_have_distinct_names() -> None:
    """pytest's default import mode imports a test file by its base name, so two of one name would collide."""
    tests = Path(__file__).parent
    names = [p.name for p in tests.rglob("test_*.py")]
    assert sorted({n for n in names if names.count(n) > 1}) == []
