"""The package's import graph has no circles: no module imports, at any depth, a module that imports it.

Every import counts, at the top of a module or inside a function (a lazy import is a circle all the same:
it only hides it until the function runs), `if TYPE_CHECKING:` ones included. The package is viva_lerobot/
and the top-level converters/ folder, which is `viva_lerobot.converters` (through the link viva_lerobot/converters,
read here from converters/ itself). Importing a submodule also runs its package's __init__.py; that implicit
step is not an edge here (a package importing its own submodules would otherwise always be a circle). Imports of a name computed
at run time (importlib.import_module(variable)) cannot be read from the source and are not counted.

On a failure the message lists each circle and, for each module in it, what it imports of the others:
break it by moving what both sides need one floor down, into a module that both import.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "viva_lerobot"
# folder -> the dotted name it is installed as
SOURCES = {ROOT / PACKAGE: PACKAGE, ROOT / "converters": f"{PACKAGE}.converters"}


def package_modules() -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (source file, whether it is a package's __init__.py)."""
    modules = {}
    for folder, dotted in SOURCES.items():
        for path in sorted(folder.rglob("*.py")):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            modules[".".join([dotted, *parts])] = (path, is_package)
    return modules


def _owner(name: str, modules) -> str | None:
    """The module of the package a dotted name lives in (itself, or the nearest enclosing module)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def imports_of(name: str, path: Path, is_package: bool, modules) -> set[str]:
    """The package's modules that the module `name` imports, anywhere in its source."""
    package = name if is_package else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from . import x, from ..a import b
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            # `from pkg import sub` imports the submodule pkg.sub; `from mod import name`, the module mod.
            targets = [f"{module}.{alias.name}" if f"{module}.{alias.name}" in modules else module
                       for alias in node.names]
        else:
            continue
        for target in targets:
            if target == PACKAGE or target.startswith(PACKAGE + "."):
                owner = _owner(target, modules)
                if owner is not None and owner != name:
                    found.add(owner)
    return found


def import_graph() -> dict[str, set[str]]:
    modules = package_modules()
    return {name: imports_of(name, path, is_package, modules) for name, (path, is_package) in modules.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(graph) + 100))
    try:
        for v in sorted(graph):
            if v not in index:
                visit(v)
    finally:
        sys.setrecursionlimit(limit)
    return sorted(found)


def test_the_package_has_no_import_circle():
    graph = import_graph()
    found = circles(graph)
    lines = []
    for component in found:
        lines.append(" <-> ".join(component))
        lines += [f"    {m} imports {sorted(graph[m] & set(component))}" for m in component]
    assert not found, "import circles:\n" + "\n".join(lines)


SCRIPTS = f"{PACKAGE}.scripts"


def arrows_up_into_scripts(graph: dict[str, set[str]]) -> list[str]:
    """Imports of the command line (viva_lerobot.scripts.*) by any module that is not itself one of the commands:
    the library sits below the commands, which parse and call it."""
    return sorted(f"{m} imports {sorted(t for t in targets if t == SCRIPTS or t.startswith(SCRIPTS + '.'))}"
                  for m, targets in graph.items()
                  if not (m == SCRIPTS or m.startswith(SCRIPTS + "."))
                  and any(t == SCRIPTS or t.startswith(SCRIPTS + ".") for t in targets))


def test_no_library_module_imports_the_command_line():
    found = arrows_up_into_scripts(import_graph())
    assert not found, "the library imports the command line (move what it needs below scripts/):\n" + "\n".join(found)


def test_the_arrow_check_sees_an_import_of_the_command_line(tmp_path, monkeypatch):
    pkg = tmp_path / PACKAGE
    (pkg / "scripts").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "scripts" / "__init__.py").write_text("")
    (pkg / "scripts" / "cli.py").write_text("from viva_lerobot import lib\n")  # down: allowed
    (pkg / "lib.py").write_text("def f():\n    from viva_lerobot.scripts.cli import g\n")  # up, lazily
    monkeypatch.setattr(sys.modules[__name__], "SOURCES", {pkg: PACKAGE})
    assert arrows_up_into_scripts(import_graph()) == [f"{PACKAGE}.lib imports ['{PACKAGE}.scripts.cli']"]


def test_the_graph_reader_sees_lazy_relative_and_package_imports(tmp_path, monkeypatch):
    """The reader itself: a circle of a lazy import, a relative one and a `from pkg import sub` is found."""
    pkg = tmp_path / PACKAGE
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from viva_lerobot.sub import b\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "b.py").write_text("from . import c\n")
    (pkg / "sub" / "c.py").write_text("from ..a import f\nimport os\n")
    (pkg / "d.py").write_text("from viva_lerobot import a\n")
    monkeypatch.setattr(sys.modules[__name__], "SOURCES", {pkg: PACKAGE})
    graph = import_graph()
    assert graph[f"{PACKAGE}.d"] == {f"{PACKAGE}.a"}
    assert circles(graph) == [[f"{PACKAGE}.a", f"{PACKAGE}.sub.b", f"{PACKAGE}.sub.c"]]
