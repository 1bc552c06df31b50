"""The installed distribution is one import namespace, ``agora``.

The repository keeps its folders at the top (``schemas/``, ``robot_core/``, ...);
``pyproject.toml`` maps each onto ``agora.<folder>``. These tests build the real
wheel and look inside it, so a package left out of the list, a data file not
shipped or a stray top-level name fails here rather than on a user's machine.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FOLDERS = ("schemas", "robot_core", "agents", "drivers", "sim", "deploy")


def _tree_packages() -> set[str]:
    found = set()
    for folder in FOLDERS:
        for init in (REPO / folder).rglob("__init__.py"):
            if "__pycache__" not in init.parts:
                found.add("agora." + ".".join(init.parent.relative_to(REPO).parts))
    return found


def test_the_package_list_names_every_package_of_the_tree():
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert set(config["packages"]) == _tree_packages()
    assert config["package-dir"] == {f"agora.{f}": f for f in FOLDERS}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> zipfile.ZipFile:
    out = tmp_path_factory.mktemp("wheel")
    source = tmp_path_factory.mktemp("source")  # setuptools builds in the source tree: not in the checkout
    for name in (*FOLDERS, "pyproject.toml", "README.md"):
        copy = shutil.copytree if (REPO / name).is_dir() else shutil.copy2
        copy(REPO / name, source / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "--quiet", "-w", str(out), str(source)], check=True, timeout=300)
    (path,) = out.glob("agora-*.whl")
    return zipfile.ZipFile(path)


@pytest.mark.slow
def test_the_wheel_installs_agora_and_nothing_else(wheel: zipfile.ZipFile):
    top = {name.split("/")[0] for name in wheel.namelist()}
    top = {name for name in top if not name.endswith(".dist-info")}
    assert top == {"agora"}


@pytest.mark.slow
def test_the_wheel_holds_every_module_and_data_file_of_the_tree(wheel: zipfile.ZipFile):
    names = set(wheel.namelist())
    for folder in FOLDERS:
        for path in (REPO / folder).rglob("*"):
            if path.is_file() and "__pycache__" not in path.parts and path.suffix in {
                    ".py", ".json5", ".toml", ".msgpack", ".service"}:
                assert f"agora/{path.relative_to(REPO)}" in names, path


@pytest.mark.slow
def test_the_wheel_names_the_command_in_the_agora_namespace(wheel: zipfile.ZipFile):
    (entry_points,) = [n for n in wheel.namelist() if n.endswith("entry_points.txt")]
    assert "agora = agora.deploy.cli:main" in wheel.read(entry_points).decode()
