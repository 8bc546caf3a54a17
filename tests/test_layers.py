"""The layers, read from the imports of every module (lazy imports inside functions too).

protocol < agents < world < deploy: a module imports only its own layer and those below. Inside
``deploy/``, the role subpackages never import the command line (``deploy.cli``,
``deploy.commands``), so a command module stays a thin shell over them.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PROJECT = ("protocol", "agents", "world", "deploy")
ALLOWED = {
    "protocol": {"protocol"},
    "agents": {"agents", "protocol"},
    "world": {"world", "agents", "protocol"},
    "deploy": {"deploy", "world", "agents", "protocol"},
}
CLI = ("deploy.cli", "deploy.commands", "deploy.cli_args", "deploy.child")


def _modules(path: Path) -> list[tuple[int, str]]:
    """Every import in a file, as ``(line, module)``; relative ones resolved."""
    package = ".".join(path.relative_to(REPO).with_suffix("").parts[:-1])
    return _imports(path.read_text(encoding="utf-8"), package)


def _imports(text: str, package: str) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                found.append((node.lineno, ".".join([*base, node.module or ""]).strip(".")))
            elif node.module:
                found.append((node.lineno, node.module))
    return found


def _files(layer: str) -> list[Path]:
    return sorted((REPO / layer).rglob("*.py"))


@pytest.mark.parametrize("layer", PROJECT)
def test_a_layer_imports_only_itself_and_below(layer: str) -> None:
    bad = []
    for path in _files(layer):
        for line, module in _modules(path):
            root = module.split(".")[0]
            if root in PROJECT and root not in ALLOWED[layer]:
                bad.append(f"{path.relative_to(REPO)}:{line} imports {module}")
    assert not bad, "\n".join(bad)


def test_deploy_roles_do_not_import_the_command_line() -> None:
    bad = []
    for path in _files("deploy"):
        rel = path.relative_to(REPO)
        if len(rel.parts) < 3 or rel.parts[1] == "commands":
            continue  # the command line itself (deploy/*.py, deploy/commands/)
        for line, module in _modules(path):
            if module.startswith(CLI):
                bad.append(f"{rel}:{line} imports {module}")
    assert not bad, "\n".join(bad)


def test_every_deploy_role_says_what_it_owns() -> None:
    roles = [p for p in (REPO / "deploy").iterdir() if (p / "__init__.py").is_file()]
    assert len(roles) >= 5
    for role in roles:
        doc = ast.get_docstring(ast.parse((role / "__init__.py").read_text(encoding="utf-8")))
        assert doc and len(doc.split()) >= 8, f"deploy/{role.name}/__init__.py has no docstring"


def test_no_module_over_400_lines() -> None:
    long = [f"{p.relative_to(REPO)}: {n}" for layer in PROJECT for p in _files(layer)
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 400]
    assert not long, "\n".join(long)


def test_the_checker_sees_an_import_that_runs_back_up() -> None:
    # The rules above are only as good as the import reader: it must see lazy and relative ones.
    text = "def f():\n    from deploy import cli\n    from ..world import batch\n"
    assert [m for _, m in _imports(text, "agents")] == ["deploy", "world"]
    assert [m for _, m in _imports("from . import vec\n", "agents")] == ["agents"]
