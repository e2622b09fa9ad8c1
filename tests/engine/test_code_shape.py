"""The engine's shape: its packages import only what their `__init__` says they may, and no function
is longer than a reader can hold (80 lines; ruff's C901 bounds the complexity)."""
from __future__ import annotations

import ast
from pathlib import Path

ENGINE = Path(__file__).resolve().parents[2] / "radiosity_addon"
LONGEST = 80
# What each package may import besides itself, as its __init__ says ("top:" a module beside bake.py).
ALLOWED = {
    "preparation": {"top:scene", "top:settings", "top:geometry", "top:rows", "top:resources", "transport"},
    "elements": {"top:scene", "top:geometry", "top:rows", "preparation", "lightmaps"},
    "transport": {"top:scene", "top:settings", "top:geometry", "top:rows", "top:report", "elements", "preparation"},
    "solvers": {"top:settings", "top:geometry", "top:rows", "elements", "transport"},
    "lightmaps": {"top:scene", "top:settings", "top:geometry", "top:rows", "top:child_process", "elements", "preparation",
                  "transport", "solvers"},
}


def engine_files():
    files = sorted(ENGINE.rglob("*.py"))
    assert len(files) > 30, "the engine's modules were not found"
    return files


def imported(path: Path) -> set[str]:
    """The engine packages and top-level modules `path` imports, by its relative imports."""
    parts = path.relative_to(ENGINE).parts
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = list(parts[:-1])[: len(parts) - node.level]
            names = base + (node.module.split(".") if node.module else [])
            targets = [names] if node.module else [names + [alias.name] for alias in node.names]
            for target in targets:
                found.add(target[0] if (ENGINE / target[0]).is_dir() else "top:" + target[0])
    return found


def test_each_package_imports_only_what_it_may():
    wrong = []
    for path in engine_files():
        package = path.relative_to(ENGINE).parts[0]
        if package in ALLOWED:
            extra = imported(path) - ALLOWED[package] - {package}
            wrong += [f"{path.relative_to(ENGINE)} imports {sorted(extra)}"] if extra else []
    assert not wrong, "\n".join(wrong)


def test_no_engine_function_is_longer_than_80_lines():
    long = []
    for path in engine_files():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > LONGEST:
                long.append(f"{path.relative_to(ENGINE)}: {node.name} is {node.end_lineno - node.lineno + 1} lines")
    assert not long, "\n".join(long)
