"""ament_python package `walk_control`: the walk stack and the simulated Nao."""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "walk_control"
HERE = Path(__file__).parent

# ROS executables (installed to lib/walk_control by setup.cfg, found by `ros2 run`): each sets
# one BLAS thread before it imports its node (walk_control.process, bringup.WALK_NODES).
NODES = {
    "pattern_generator": "walk_control.process:pattern_generator",
    "zmp_controller": "walk_control.process:zmp_controller",
    "swing_leg": "walk_control.process:swing_leg",
    "ik": "walk_control.process:ik",
    "sim_bridge": "walk_control.process:sim_bridge",
}


def _requirements() -> list[str]:
    lines = (HERE / "requirements.txt").read_text().splitlines()
    return [ln.strip() for ln in lines if ln.strip() and not ln.startswith("#")]


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(
        include=["walk_control", "walk_control.*", "sim_bridge", "sim_bridge.*"]
    ),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", [str(p) for p in sorted(Path("config").glob("*.yaml"))]),
        (
            f"share/{PACKAGE}/config/overlays",
            [str(p) for p in sorted(Path("config/overlays").glob("*.yaml"))],
        ),
        (f"share/{PACKAGE}/launch", [str(p) for p in sorted(Path("launch").glob("*.py"))]),
    ],
    install_requires=_requirements(),
    python_requires=">=3.11",
    zip_safe=True,
    entry_points={
        "console_scripts": [f"{name} = {target}" for name, target in NODES.items()]
        + ["nao-walk = walk_control.cli:main"],
    },
)
