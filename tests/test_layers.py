"""The layers, read from the imports: control <- sim <- app (nothing imports a layer above its
own), and no import circle between modules (imports inside TYPE_CHECKING blocks count too: a
type is a dependency)."""

import ast
from pathlib import Path

from blindgrasp.compiled import package_roots

LAYER = {"control": 0, "sim": 1, "app": 2}
# Inside app/: the simulation loop at the bottom, the lesson player on it, the web page on both,
# the tools (bench, soak, the headless client) on the page, the Python API, the command line on it.
APP_LAYER = {"loop": 0, "lesson": 1, "web": 2, "tools": 3, "api": 4, "cli": 5, "__main__": 6}


def _modules() -> dict[str, Path]:
    out = {}
    for package, root in package_roots().items():
        for path in root.rglob("*.py"):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(["blindgrasp", package, *parts])] = path
    return out


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules a file imports (anywhere in it), as module names."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        for name in names:
            while name and name not in modules:
                name = name.rpartition(".")[0]
            if name:
                found.add(name)
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(path, modules) - {name} for name, path in modules.items()}


def test_no_layer_imports_one_above_it():
    upward = []
    for module, deps in _graph().items():
        for dep in deps:
            if LAYER[dep.split(".")[1]] > LAYER[module.split(".")[1]]:
                upward.append(f"{module} -> {dep}")
    assert not upward, "imports that run up the layers (control <- sim <- app): " + ", ".join(sorted(upward))


def _app_part(module: str) -> str | None:
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "app" else None


def test_app_s_parts_import_only_the_parts_below():
    """app/loop knows nothing of the page; the page nothing of the tools or the command line."""
    upward, unplaced = [], set()
    for module, deps in _graph().items():
        part = _app_part(module)
        if part is None:
            continue
        if part not in APP_LAYER:
            unplaced.add(module)
            continue
        for dep in deps:
            other = _app_part(dep)
            if other in APP_LAYER and other != part and APP_LAYER[other] >= APP_LAYER[part]:
                upward.append(f"{module} -> {dep}")
    assert not unplaced, f"modules of app/ in no part (APP_LAYER): {sorted(unplaced)}"
    assert not upward, "imports that run up app/'s parts (loop <- lesson <- web <- tools <- api <- cli): " + ", ".join(
        sorted(upward)
    )


def _is_package_init(module: str, dep: str) -> bool:
    """A package's __init__ and its own submodules: Python runs the __init__ first, so a submodule
    importing a name its package re-exports is not a circle of modules."""
    return dep.startswith(module + ".") or module.startswith(dep + ".")


def test_no_import_circle():
    graph = _graph()
    graph = {m: {d for d in deps if not _is_package_init(m, d)} for m, deps in graph.items()}
    seen, stack, circles = set(), [], []

    def visit(node):
        if node in stack:
            circles.append(stack[stack.index(node) :] + [node])
            return
        if node in seen:
            return
        seen.add(node)
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            visit(dep)
        stack.pop()

    for module in sorted(graph):
        visit(module)
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


def test_the_reader_finds_imports():
    """The checks above would pass on a reader that finds nothing: it finds the known edges."""
    graph = _graph()
    assert "blindgrasp.control.kinematics" in graph["blindgrasp.sim.backends.mujoco_kernels"]
    assert "blindgrasp.app.loop.simloop" in graph["blindgrasp.app.web.server"]
    assert "blindgrasp.app.web.panel.host" in graph["blindgrasp.app.web.panel"]


def test_no_exception_is_swallowed_without_its_reason():
    """A handler of Exception (or bare except) whose body is only `pass` hides bugs: each must say
    why on its line (a comment), or report what it caught."""
    silent = []
    for path in _modules().values():
        lines = path.read_text(encoding="utf-8").splitlines()
        for node in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(node, ast.ExceptHandler):
                continue
            broad = node.type is None or (
                isinstance(node.type, ast.Name) and node.type.id in ("Exception", "BaseException")
            )
            quiet = all(isinstance(s, ast.Pass) for s in node.body)
            said = "#" in lines[node.lineno - 1] or any("#" in lines[s.lineno - 1] for s in node.body)
            if broad and quiet and not said:
                silent.append(f"{path.name}:{node.lineno}")
    assert not silent, f"exceptions swallowed without a word: {silent}"
