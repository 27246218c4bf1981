"""The package layers (docs/design.md §2), checked on the source so they cannot rot.

Base modules (constants, geometry, errors, messages, trials, bus, config, tactile, data) import
no service and no composition module; a service imports only base modules and its own package;
composition (stack, experiments, tools, cli, testing) may import anything. Every import counts,
also one inside a function or under TYPE_CHECKING: a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SERVICES = ("sensor", "predictor", "controller", "arm")
BASE = ("constants", "geometry", "errors", "extras", "markdown", "messages", "pool")
BASE += ("skin_mechanics",)
BASE += ("trials",)
BASE += ("bus", "config", "tactile", "data", "ros2")  # packages
COMPOSITION = ("stack", "experiments", "tools", "cli", "testing")


def module_files() -> dict[str, Path]:
    """Import name -> source file of every module of the slipguard package."""
    roots = {"slipguard": ROOT / "shared"} | {
        f"slipguard.{s}": ROOT / "services" / s for s in SERVICES
    }
    out = {}
    for package, root in roots.items():
        for path in root.rglob("*.py"):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join((package, *parts))] = path
    return out


def imports(path: Path) -> set[str]:
    """slipguard modules `path` imports (absolute names; `from x import y` counts x.y too)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):  # absolute only: ruff bans relative imports
            base = node.module or ""
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names}
    return {name for name in found if name == "slipguard" or name.startswith("slipguard.")}


def layer(module: str) -> str:
    """base, a service's name, or composition."""
    top = module.split(".")[1] if module.count(".") else ""
    if top in SERVICES:
        return top
    if top in COMPOSITION or top in ("__main__", ""):
        return "composition"
    if top in BASE:
        return "base"
    raise AssertionError(f"{module}: not in a layer (add it to BASE or COMPOSITION)")


MODULES = module_files()


def test_every_module_is_in_a_layer():
    assert len(MODULES) > 80
    for module in MODULES:
        layer(module)


@pytest.mark.parametrize("module", sorted(m for m in MODULES if layer(m) != "composition"))
def test_base_and_service_modules_import_only_what_their_layer_may(module: str):
    own = layer(module)
    wrong = []
    for name in imports(MODULES[module]):
        if name == "slipguard" or name not in MODULES:
            continue  # the package itself, or a name imported from a module (counted there)
        target = layer(name)
        allowed = target == "base" or (own != "base" and target == own)
        if not allowed:
            wrong.append(f"{name} ({target})")
    assert not wrong, f"{module} ({own}) imports {', '.join(sorted(wrong))}"


def test_the_check_sees_a_lazy_import_across_layers(tmp_path: Path):
    """The walk finds an import inside a function (so the test above can fail)."""
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from slipguard.stack.runner import run_trial\n")
    assert "slipguard.stack.runner" in imports(src)
