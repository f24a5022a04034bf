"""The package builds with colcon into a ROS install layout that ``ros2 run/launch`` expect."""

from __future__ import annotations

import ast
import os
import py_compile
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PKG = "walk_control"
EXECUTABLES = ("pattern_generator", "zmp_controller", "swing_leg", "ik", "sim_bridge")


def _colcon() -> str | None:
    here = Path(sys.executable).parent / "colcon"
    return str(here) if here.exists() else shutil.which("colcon")


@pytest.fixture(scope="module")
def install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``colcon build`` of the repository into a scratch build/install/log (not the repo)."""
    colcon = _colcon()
    if colcon is None:
        pytest.skip("colcon not installed (pip install colcon-common-extensions)")
    tmp = tmp_path_factory.mktemp("colcon")
    before = set(os.listdir(REPO))
    t0 = time.monotonic()
    out = subprocess.run(
        [
            colcon,
            "--log-base",
            str(tmp / "log"),
            "build",
            "--paths",  # exactly this package: no crawl through .venv, out/, ...
            str(REPO),
            "--build-base",
            str(tmp / "build"),
            "--install-base",
            str(tmp / "install"),
            "--packages-select",
            PKG,
            "--event-handlers",
            "console_direct-",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp,
    )
    print(f"colcon build: {time.monotonic() - t0:.1f} s, exit {out.returncode}")
    print(out.stdout[-2000:], out.stderr[-2000:])
    assert out.returncode == 0
    leftovers = set(os.listdir(REPO)) - before
    assert not leftovers & {"build", "install", "log", f"{PKG}.egg-info"}, leftovers
    return tmp / "install" / PKG


def test_ament_index_registers_package(install: Path) -> None:
    """The ament index marker is installed and ament_index_python finds the share directory."""
    marker = install / "share" / "ament_index" / "resource_index" / "packages" / PKG
    assert marker.is_file()
    code = (
        "from ament_index_python.packages import get_package_share_directory as g, "
        "get_package_prefix as p\n"
        f"print(g({PKG!r})); print(p({PKG!r}))"
    )
    env = {**os.environ, "AMENT_PREFIX_PATH": str(install)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    print(out.stdout, out.stderr[-500:])
    share, prefix = out.stdout.split()
    assert Path(share) == install / "share" / PKG
    assert Path(prefix) == install


def test_executables_in_lib(install: Path) -> None:
    """lib/walk_control/ holds every node executable (``ros2 run walk_control <exe>``)."""
    lib = install / "lib" / PKG
    found = sorted(p.name for p in lib.iterdir())
    print(found)
    for exe in EXECUTABLES:
        path = lib / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
        text = path.read_text()
        assert text.startswith("#!") and "python" in text.splitlines()[0]
        assert re.search(rf"\b{exe}\b", text), text  # its entry point
    assert not any((install / "bin" / e).exists() for e in EXECUTABLES)
    # The installed entry-point machinery works: the dispatcher prints its help.
    site = next((install / "lib").glob("python3*/site-packages"))
    env = {**os.environ, "AMENT_PREFIX_PATH": str(install), "PYTHONPATH": str(site)}
    out = subprocess.run(
        [str(lib / "nao-walk")], capture_output=True, text=True, env=env, cwd=install
    )
    print(out.returncode, out.stdout[:300], out.stderr[-500:])
    assert out.returncode == 2 and "usage: nao-walk" in out.stdout


def test_share_has_config_launch_and_manifest(install: Path) -> None:
    """share/walk_control holds package.xml, every config/*.yaml (and the overlays) and every
    launch file."""
    share = install / "share" / PKG
    assert (share / "package.xml").is_file()
    for sub, pattern in (("config", "*.yaml"), ("config/overlays", "*.yaml"), ("launch", "*.py")):
        want = sorted(p.name for p in (REPO / sub).glob(pattern))
        got = sorted(p.name for p in (share / sub).glob(pattern))
        print(sub, got)
        assert want and got == want
    assert (share / "launch" / "walk.launch.py").is_file()


def test_installed_package_finds_its_config(install: Path, tmp_path: Path) -> None:
    """The installed Python package imports from the install space and reads share/config."""
    site = next((install / "lib").glob("python3*/site-packages"))
    code = (
        "import walk_control.core.params as p, walk_control.bringup as b\n"
        "print(p.__file__); print(p.config_path('controller.yaml')); print(p.CONFIG_DIR)\n"
        "print(b.REALTIME_PARAMS); print(len(b.config_params_files()))"
    )
    env = {**os.environ, "AMENT_PREFIX_PATH": str(install), "PYTHONPATH": str(site)}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path
    )
    print(out.stdout, out.stderr[-800:])
    assert out.returncode == 0
    module, cfg, cfg_dir, overlay, n_files = out.stdout.split()
    share_cfg = install / "share" / PKG / "config"
    assert Path(module).is_relative_to(site)
    assert Path(cfg) == share_cfg / "controller.yaml"
    # what the bring-up loads (every node's files, the real-time overlay) comes from share/ too
    assert Path(cfg_dir) == share_cfg
    assert Path(overlay) == share_cfg / "overlays" / "realtime.yaml" and Path(overlay).is_file()
    assert int(n_files) == len(list((REPO / "config").glob("*.yaml")))


def test_launch_file_compiles_and_lists_executables(tmp_path: Path) -> None:
    """launch/walk.launch.py is valid Python naming the five executables (launch absent here)."""
    path = REPO / "launch" / "walk.launch.py"
    py_compile.compile(str(path), cfile=str(tmp_path / "walk.launch.pyc"), doraise=True)
    tree = ast.parse(path.read_text())
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in names
    exes = next(
        ast.literal_eval(n.value)
        for n in tree.body
        if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "EXECUTABLES"
    )
    print(exes)
    assert sorted(exes) == sorted(EXECUTABLES)
