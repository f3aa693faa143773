"""The wheel as a user installs it: one top-level name, every shipped config inside, the
package list complete, and the base install's commands free of the extras.

The wheel is built once per session (``pip wheel --no-deps``) and unpacked or installed
with ``--no-deps --target`` beside the test environment's own dependencies, so these tests
need no download. ``make check-install`` does the same in a fresh venv from PyPI.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]
#: the source folder of each installed package prefix
FOLDERS = {
    "trav_env": "trav_env",
    "trav_env.baselines": "baselines",
    "trav_env.training": "training",
}
#: modules of the extras, hidden from the base-install runs below
EXTRA_MODULES = (
    "torch",
    "stable_baselines3",
    "sb3_contrib",
    "yaml",
    "tensorboard",
    "minari",
    "pyarrow",
    "h5py",
    "ray",
    "casadi",
)

#: a sitecustomize that makes the extras' modules unimportable, as on a base install
NO_EXTRAS = f"""
import importlib.util
import sys

HIDDEN = {EXTRA_MODULES!r}


class Hide:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in HIDDEN:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None


sys.meta_path.insert(0, Hide())
_find_spec = importlib.util.find_spec
importlib.util.find_spec = lambda name, package=None: (
    None if name.split(".")[0] in HIDDEN else _find_spec(name, package)
)
"""

pytestmark = pytest.mark.xdist_group("wheel")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(out),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
        timeout=600,
    )
    (path,) = out.glob("trav_env-*.whl")
    return path


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """The wheel installed alone in a folder: ``PYTHONPATH`` puts it before the checkout."""
    target = tmp_path_factory.mktemp("site")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "-q",
            "--target",
            str(target),
            str(wheel),
        ],
        check=True,
        capture_output=True,
        timeout=600,
    )
    (target / "sitecustomize.py").write_text(NO_EXTRAS)
    return target


def _names(wheel: Path) -> list[str]:
    with zipfile.ZipFile(wheel) as archive:
        return archive.namelist()


def test_the_wheel_has_one_top_level_name(wheel):
    names = _names(wheel)
    (top_level,) = [n for n in names if n.endswith(".dist-info/top_level.txt")]
    with zipfile.ZipFile(wheel) as archive:
        assert archive.read(top_level).decode().split() == ["trav_env"]
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"trav_env"}
    assert "trav_env/baselines/scvx/algorithm.py" in names
    assert "trav_env/training/commands/evaluate.py" in names


def test_every_package_folder_is_listed_for_the_wheel():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert config["package-dir"] == FOLDERS
    found = [
        ".".join((prefix, *init.parent.relative_to(ROOT / folder).parts))
        for prefix, folder in FOLDERS.items()
        for init in (ROOT / folder).rglob("__init__.py")
    ]
    # data folders that setuptools would take for packages (every part an identifier) are
    # listed too, or it warns at every install that they are missing
    for prefix, folder in FOLDERS.items():
        for path in (ROOT / folder).rglob("*"):
            parts = path.relative_to(ROOT / folder).parts
            if (
                path.is_dir()
                and path.name != "__pycache__"
                and not (path / "__init__.py").exists()
                and all(part.isidentifier() for part in parts)
            ):
                found.append(".".join((prefix, *parts)))
    assert sorted(config["packages"]) == sorted(found)


def _named_configs() -> set[str]:
    """Every ``training/...yml`` path the README, the docs or the shipped index names."""
    texts = [(ROOT / "README.md").read_text()]
    texts += [p.read_text() for p in (ROOT / "docs").rglob("*.md")]
    texts += [(ROOT / "training/reference_policies/index.json").read_text()]
    for run in (ROOT / "training/reference_policies").rglob("*.json"):
        texts.append(run.read_text())
    named = {m for text in texts for m in re.findall(r"training/hyperparams/[\w./-]+\.yml", text)}
    # the shipped records name configs relative to the package's hyperparams folder
    records = (ROOT / "training/reference_policies").rglob("run.json")
    named |= {f"training/hyperparams/{json.loads(r.read_text())['hyperparams']}" for r in records}
    index = json.loads((ROOT / "training/reference_policies/index.json").read_text())
    named |= {
        f"training/hyperparams/{m}"
        for entry in index
        for m in re.findall(r"--config\s+([\w./-]+\.yml)", entry.get("command", ""))
    }
    return named


def test_every_named_config_is_in_the_wheel(wheel):
    names = set(_names(wheel))
    named = _named_configs()
    assert len(named) >= 3
    missing = sorted(n for n in named if f"trav_env/{n}" not in names)
    assert not missing
    shipped = json.loads((ROOT / "training/reference_policies/index.json").read_text())
    for entry in shipped:
        path = f"trav_env/training/reference_policies/{entry['path']}"
        assert path in names or any(n.startswith(path + "/") for n in names), path


def _run(installed: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {
        "PYTHONPATH": str(installed),
        "PATH": "/usr/bin:/bin",
        "HOME": str(cwd),
        "MINARI_DATASETS_PATH": str(cwd / "ds"),
    }
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600
    )


def test_a_local_training_folder_does_not_shadow_the_package(installed, tmp_path):
    for name in ("training", "baselines"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("raise ImportError('the user folder')\n")
    (tmp_path / "training.py").write_text("raise ImportError('the user file')\n")
    code = (
        "import trav_env.training.cli as c, trav_env.baselines as b; "
        "print(c.__file__); print(b.__file__)"
    )
    result = _run(installed, tmp_path, "-c", code)
    assert result.returncode == 0, result.stderr
    assert all(line.startswith(str(installed)) for line in result.stdout.split())


def test_no_other_top_level_name_imports(installed, tmp_path):
    for name in ("baselines", "training"):
        result = _run(installed, tmp_path, "-c", f"import {name}")
        assert result.returncode != 0 and "ModuleNotFoundError" in result.stderr


CLI = ("-m", "trav_env.training.cli")


@pytest.mark.parametrize(
    "args",
    [
        ["--help"],
        ["bench", "--help"],
        ["map", "--scenario", "paper"],
        ["rollout", "--agent", "astar-pp"],
        ["evaluate", "--agents", "scvx", "astar-pp", "--episodes", "2"],
        [
            "dataset",
            "--agent",
            "straight",
            "--episodes",
            "2",
            "--format",
            "npz",
            "--id",
            "trav-env/straight-v0",
        ],
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_base_install_commands_run_without_extras(installed, tmp_path, args):
    result = _run(installed, tmp_path, *CLI, *args)
    assert result.returncode == 0, result.stderr[-2000:]
    loaded = _run(
        installed,
        tmp_path,
        "-c",
        "import sys, runpy; sys.argv = ['trav-env', '--help']; "
        "import trav_env.training.cli as c; c.build_parser([]); "
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {EXTRA_MODULES!r}))",
    )
    assert loaded.stdout.strip() == "[]", loaded.stderr


@pytest.mark.parametrize(
    ("args", "extra"),
    [
        (["train", "--help"], "train"),
        (["imitate", "--help"], "train"),
        (["bench", "train"], "train"),
        (["evaluate", "--agents", "scvx", "sac:model.zip", "--episodes", "1"], "train"),
        (
            [
                "dataset",
                "--agent",
                "straight",
                "--episodes",
                "1",
                "--id",
                "trav-env/s-v0",
            ],
            "data",
        ),
    ],
    ids=lambda a: " ".join(a[:2]) if isinstance(a, list) else a,
)
def test_a_command_that_needs_an_extra_names_it_in_one_line(installed, tmp_path, args, extra):
    result = _run(installed, tmp_path, *CLI, *args)
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert f'pip install "trav-env[{extra}]"' in lines[0]
    assert not (tmp_path / "ds").exists()
