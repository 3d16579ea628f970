"""The package's shape: no import cycles, a light `import qpcom`, one driver, no private
internals of other libraries, function-level imports only for optional dependencies."""

from __future__ import annotations

import ast
import inspect
import subprocess
import sys
from pathlib import Path

import qpcom

PACKAGE = Path(qpcom.__file__).parent
HEAVY = {"scipy", "matplotlib", "tornado", "qpsolvers", "osqp", "proxsuite", "daqp", "pinocchio"}
# What may be imported inside a function: optional dependencies only (a QP back end that
# the registry loads by name is imported with importlib, not an import statement).
OPTIONAL = {"tornado", "pinocchio", "pink", "daqp", "quadprog", "clarabel", "piqp", "tkinter"}
# matplotlib's GUI back ends that need one of them (TkAgg needs tkinter, WebAgg tornado).
OPTIONAL_MODULES = {
    "matplotlib.backends.backend_tkagg",
    "matplotlib.backends.backend_webagg",
    "matplotlib.backends.backend_webagg_core",
}


def modules() -> dict[str, tuple[Path, ast.Module]]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(rel.parts)
        if name.endswith(".__init__"):
            name = name[: -len(".__init__")]
        out[name] = (path, ast.parse(path.read_text(encoding="utf-8")))
    return out


def imported(name: str, path: Path, node: ast.AST) -> list[str]:
    """The absolute module names an import statement names."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom):
        if node.level:
            base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
            base = base[: len(base) - (node.level - 1)]
            mod = ".".join(base + ([node.module] if node.module else []))
        else:
            mod = node.module or ""
        return [mod] + [f"{mod}.{a.name}" for a in node.names]
    return []


def type_checking_blocks(tree: ast.Module) -> set[int]:
    """Line numbers inside ``if TYPE_CHECKING:`` blocks (not run: no edges)."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                lines.update(range(child.lineno, (child.end_lineno or child.lineno) + 1))
    return lines


def import_graph() -> dict[str, set[str]]:
    mods = modules()
    graph: dict[str, set[str]] = {}
    for name, (path, tree) in mods.items():
        skip = type_checking_blocks(tree)
        edges = set()
        for node in ast.walk(tree):
            if getattr(node, "lineno", None) in skip:
                continue
            for target in imported(name, path, node):
                if target in mods and target != name:
                    edges.add(target)
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(v: str) -> list[str] | None:
        state[v] = 1
        stack.append(v)
        for w in sorted(graph[v]):
            if state.get(w) == 1:
                return stack[stack.index(w) :] + [w]
            if w not in state:
                found = visit(w)
                if found:
                    return found
        stack.pop()
        state[v] = 2
        return None

    for v in sorted(graph):
        if v not in state:
            found = visit(v)
            if found:
                return found
    return None


def test_the_static_import_graph_has_no_cycle():
    graph = import_graph()
    assert len(graph) > 20
    assert find_cycle(graph) is None, f"import cycle: {' -> '.join(find_cycle(graph) or [])}"


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_module_imports_the_package_root():
    for path, tree in modules().values():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module == "qpcom":
                raise AssertionError(f"{path}:{node.lineno} imports from the package root")
            if isinstance(node, ast.Import) and any(a.name == "qpcom" for a in node.names):
                raise AssertionError(f"{path}:{node.lineno} imports the package root")


def test_function_level_imports_are_optional_dependencies_only():
    offending = []
    for name, (path, tree) in modules().items():
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                for target in imported(name, path, node):
                    if target.split(".")[0] not in OPTIONAL and target not in OPTIONAL_MODULES:
                        offending.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {target}")
                    break
    assert not offending, "imports inside functions:\n" + "\n".join(offending)


def test_no_private_internals_of_other_libraries():
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        for needle in ("_umath_linalg", "/proc/self/maps", "numpy.core.", "np.core."):
            assert needle not in text, f"{path} uses {needle}"


def test_import_qpcom_is_light():
    code = (
        "import sys, qpcom; print(sorted(m for m in sys.modules "
        f"if m.split('.')[0] in {sorted(HEAVY)!r}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_public_surface_is_small_sorted_and_resolves():
    assert qpcom.__all__ == sorted(qpcom.__all__)
    assert 15 <= len(qpcom.__all__) <= 28  # planar and spatial models, tasks, scenarios
    for name in qpcom.__all__:
        assert getattr(qpcom, name) is not None
    assert "trace" in dir(qpcom)


def test_one_driver_without_a_fast_path():
    params = inspect.signature(qpcom.solve).parameters
    assert "fast_path" not in params
    assert not hasattr(qpcom.driver, "_drive_com")


def test_the_version_has_one_source():
    from importlib import metadata

    assert metadata.version("qpcom") == qpcom.__version__
    text = (PACKAGE.parent / "pyproject.toml").read_text(encoding="utf-8")
    assert 'version = "' not in text.split("[project]")[1].split("[")[0]
