"""The layers: the core (``trav_env`` less its two upper packages) imports nothing of
``trav_env.baselines`` or ``trav_env.training``, and ``trav_env.baselines`` nothing of
``trav_env.training``; each module imports in a fresh interpreter with the layers above it
blocked, and no module names a higher layer in an import or an entry-point string."""

from __future__ import annotations

import ast
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import trav_env
import trav_env.baselines
import trav_env.training

ROOT = Path(__file__).resolve().parents[1]
BASELINES = "trav_env.baselines"
TRAINING = "trav_env.training"
#: each layer: its source folder, its modules' prefix, and the layers above it.
LAYERS = {
    "core": (ROOT / "trav_env", "trav_env", (BASELINES, TRAINING)),
    "baselines": (ROOT / "baselines", BASELINES, (TRAINING,)),
}

#: A meta-path hook that makes importing the named packages (and their modules) fail.
BLOCKER = """
import sys

class Block:
    def __init__(self, names):
        self.names = names

    def find_spec(self, name, path=None, target=None):
        if any(name == n or name.startswith(n + ".") for n in self.names):
            raise ImportError(f"layering: {{name}} is above this layer")
        return None

sys.meta_path.insert(0, Block({blocked!r}))
import importlib
for module in {modules!r}:
    importlib.import_module(module)
print("ok")
"""


def _modules(package, skip: tuple[str, ...] = ()) -> list[str]:
    names = [
        info.name for info in pkgutil.walk_packages(package.__path__, prefix=f"{package.__name__}.")
    ]
    return [n for n in names if not any(n == s or n.startswith(s + ".") for s in skip)]


def _run(modules: list[str], blocked: tuple[str, ...]) -> subprocess.CompletedProcess:
    code = BLOCKER.format(blocked=list(blocked), modules=modules)
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300
    )


@pytest.mark.parametrize("layer", ["core", "baselines"])
def test_every_module_imports_with_the_layers_above_blocked(layer):
    _, prefix, blocked = LAYERS[layer]
    package = trav_env if layer == "core" else trav_env.baselines
    modules = [prefix, *_modules(package, skip=blocked)]
    assert len(modules) > 5
    result = _run(modules, blocked)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip() == "ok"


def test_the_blocker_does_block():
    result = _run([f"{TRAINING}.evaluation"], (BASELINES,))
    assert result.returncode != 0 and "layering" in result.stderr


def _higher(name: str, forbidden: tuple[str, ...]) -> bool:
    return any(name == f or name.startswith(f + ".") for f in forbidden)


def _core_files(folder: Path) -> list[Path]:
    return sorted(folder.rglob("*.py"))


@pytest.mark.parametrize("layer", ["core", "baselines"])
def test_no_module_names_a_higher_layer_in_its_imports(layer):
    """Static check, lazy imports inside functions included (the fresh-interpreter test only
    sees what runs at import)."""
    folder, _, forbidden = LAYERS[layer]
    offenders = []
    for path in _core_files(folder):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            else:
                continue
            offenders += [f"{path.relative_to(ROOT)}: {n}" for n in names if _higher(n, forbidden)]
    assert not offenders, offenders


#: a string that names a module to import: an entry point ``pkg.mod:attr`` or a dotted path.
MODULE_STRING = re.compile(r"^[A-Za-z_][\w.]*(:[A-Za-z_]\w*)?$")


@pytest.mark.parametrize("layer", ["core", "baselines"])
def test_no_string_names_a_higher_layer(layer):
    """Entry points and ``importlib`` strings are arrows too: no string constant of a layer
    (docstrings aside) names a module above it."""
    folder, _, forbidden = LAYERS[layer]
    offenders = []
    for path in _core_files(folder):
        tree = ast.parse(path.read_text())
        docstrings = {
            id(node.body[0].value)
            for node in ast.walk(tree)
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            and node.body
            and isinstance(node.body[0], ast.Expr)
            and isinstance(node.body[0].value, ast.Constant)
        }
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Constant)
                and isinstance(node.value, str)
                and id(node) not in docstrings
                and MODULE_STRING.match(node.value)
                and _higher(node.value.split(":")[0], forbidden)
            ):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value!r}")
    assert not offenders, offenders


def test_the_string_check_sees_an_entry_point(tmp_path):
    """The check above recognises the form an upward registration takes."""
    entry = f"{BASELINES}.references:make_travtrack_env"
    assert MODULE_STRING.match(entry) and _higher(entry.split(":")[0], (BASELINES,))


def test_core_registrations_point_into_the_core():
    from trav_env.registration import ENVIRONMENTS

    for env_id, points in ENVIRONMENTS.items():
        for point in points:
            assert not _higher(point.split(":")[0], (BASELINES, TRAINING)), (env_id, point)
    for env_id in ENVIRONMENTS:
        spec = gym.spec(env_id)
        for point in (spec.entry_point, spec.vector_entry_point):
            assert isinstance(point, str) and point.startswith("trav_env."), point
            assert not _higher(point.split(":")[0], (BASELINES, TRAINING)), point
