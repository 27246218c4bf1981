"""A non-editable install (`pip install .`, as the Dockerfile does) holds every module.

An editable install finds modules in the source tree, so a subpackage missing from pyproject's
package list would only break the container and users' installs. Here the project is built as
a wheel into a fresh directory and every module is imported from there, in a new interpreter.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

IMPORT_ALL = """
import importlib, pathlib, pkgutil, sys
target = pathlib.Path(sys.argv[1]).resolve()
sys.path.insert(0, str(target))
import slipguard
assert pathlib.Path(slipguard.__file__).resolve().is_relative_to(target), slipguard.__file__
names = [m.name for m in pkgutil.walk_packages(slipguard.__path__, "slipguard.")
         if not m.name.endswith("__main__")]
for name in names:
    module = importlib.import_module(name)
    assert pathlib.Path(module.__file__).resolve().is_relative_to(target), module.__file__
print(len(names))
"""


@pytest.mark.slow
def test_a_wheel_install_imports_every_module_of_the_tree(tmp_path: Path):
    source, target = tmp_path / "src", tmp_path / "site"  # a copy: no stale build/ of ours
    junk = shutil.ignore_patterns("build", "*.egg-info", "__pycache__", ".*", "runs", "tests")
    shutil.copytree(ROOT, source, ignore=junk)
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target),
         str(source)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    tree = [p for d in ("shared", "services") for p in (ROOT / d).rglob("*.py")]
    expected = len([p for p in tree if p.name != "__main__.py"]) - 1  # slipguard itself
    out = subprocess.run([sys.executable, "-c", IMPORT_ALL, str(target)],
                         capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    assert int(out.stdout.split()[-1]) == expected, (out.stdout, expected)
