"""The layers: ``trav_env`` imports nothing of ``baselines`` or ``training``, ``baselines``
nothing of ``training``; each module imports in a fresh interpreter with the layers above
it blocked."""

from __future__ import annotations

import ast
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import baselines
import trav_env

ROOT = Path(__file__).resolve().parents[1]

#: A meta-path hook that makes importing the named top-level packages fail.
BLOCKER = """
import sys

class Block:
    def __init__(self, names):
        self.names = names

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.names:
            raise ImportError(f"layering: {{name}} is above this layer")
        return None

sys.meta_path.insert(0, Block({blocked!r}))
import importlib
for module in {modules!r}:
    importlib.import_module(module)
print("ok")
"""


def _modules(package) -> list[str]:
    return [
        info.name for info in pkgutil.walk_packages(package.__path__, prefix=f"{package.__name__}.")
    ]


def _run(modules: list[str], blocked: set[str]) -> subprocess.CompletedProcess:
    code = BLOCKER.format(blocked=sorted(blocked), modules=modules)
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300
    )


@pytest.mark.parametrize(
    ("package", "blocked"),
    [(trav_env, {"baselines", "training"}), (baselines, {"training"})],
    ids=["trav_env", "baselines"],
)
def test_every_module_imports_with_the_layers_above_blocked(package, blocked):
    modules = [package.__name__, *_modules(package)]
    result = _run(modules, blocked)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip() == "ok"


def test_the_blocker_does_block():
    result = _run(["training.evaluation"], {"baselines"})
    assert result.returncode != 0 and "layering" in result.stderr


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [("trav_env", ("baselines", "training")), ("baselines", ("training",))],
)
def test_no_module_names_a_higher_layer_in_its_imports(package, forbidden):
    """Static check, lazy imports inside functions included (the fresh-interpreter test only
    sees what runs at import)."""
    offenders = []
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            else:
                continue
            offenders += [
                f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] in forbidden
            ]
    assert not offenders, offenders
