"""Launch the simulated Nao and the four walk nodes on a real ROS 2 install.

``ros2 launch walk_control walk.launch.py [use_sim_time:=true] [realtime:=true]`` after
``colcon build``. Each node gets every parameter file in ``share/walk_control/config`` (a node
reads its own section and ``/**``) and ``use_sim_time``, exactly as ``nao-walk up`` starts
them (walk_control.bringup); the bridge publishes ``/clock``. ``realtime:=true`` adds
``config/overlays/realtime.yaml`` last, as ``nao-walk up --realtime`` does (wall-clock 100 Hz,
the DCM delay, SCHED_FIFO ranks per process).
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription

PACKAGE = "walk_control"
# The executables of setup.py (lib/walk_control/<name>), bridge first.
EXECUTABLES = ("sim_bridge", "pattern_generator", "zmp_controller", "swing_leg", "ik")


def _nodes(context, *args, **kwargs) -> list[Node]:
    share = Path(get_package_share_directory(PACKAGE))
    params_files = [str(p) for p in sorted((share / "config").glob("*.yaml"))]
    if LaunchConfiguration("realtime").perform(context).lower() in ("true", "1"):
        params_files.append(str(share / "config" / "overlays" / "realtime.yaml"))
    use_sim_time = ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)
    return [
        Node(
            package=PACKAGE,
            executable=name,
            name=name,
            output="screen",
            emulate_tty=True,
            # the bridge makes /clock (and steps on wall-clock timers): never on sim time
            parameters=[
                *params_files,
                {"use_sim_time": False if name == "sim_bridge" else use_sim_time},
            ],
        )
        for name in EXECUTABLES
    ]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "use_sim_time", default_value="true", description="run on the bridge's /clock"
            ),
            DeclareLaunchArgument(
                "realtime",
                default_value="false",
                description="wall-clock 100 Hz, SCHED_FIFO ranks (config/overlays/realtime.yaml)",
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
