"""``--set NODE.PARAM=VALUE``: one override drives the ROS-free loop and the node graph.

An override names a node of the graph and a parameter as in the ROS parameter files
(``zmp_controller.observer_gain_scale``, ``sim_bridge.actuator.delay_cycles``,
``swing_leg.step_modification.min_norm``; ``/**.com_height`` for every node). It is checked as
the node would check it at start-up: the name must be one the node declares, and the node's
parameter dataclasses are built from the node's view of the shipped config files plus the
overrides (:func:`walk_control.core.params.from_mapping`, each dataclass's own validation).

For the graph the overrides are :class:`walk_control.bringup.Graph`'s ``params`` as they are.
For the ROS-free loop they are written into a copy of the config files (into the section the
loop's loader reads) and the loop's own loaders read that copy (:func:`build_loop_config`), so
there is no second copy of any validation. Parameters that only schedule the graph (time-outs,
stamped commands, diagnostics) are accepted and have no effect on the loop; parameters the
loop cannot honour (a node-local copy of a shared ``/**`` value, the IK node's hip-yaw choice)
are refused with the reason.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import hashlib
import json
import tempfile
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from walk_control.core.params import CONFIG_DIR, ParameterError, from_mapping, load_file

Overrides = dict[str, dict[str, Any]]  # node -> {parameter: value}

SHARED = "/**"
NODES = ("sim_bridge", "pattern_generator", "zmp_controller", "swing_leg", "ik")
#: config files of the loop, in the order the graph passes them (bringup.config_params_files)
CONFIG_FILES = ("controller.yaml", "kinematics.yaml", "mpc.yaml", "sim.yaml", "walk.yaml")
#: values every node reads from ``/**``; a node-local copy would split graph and loop
SHARED_KEYS = frozenset({"dt", "com_height", "gravity", "preview_samples", "measurement_delay"})
#: graph scheduling only (lockstep plumbing, diagnostics): no effect on a lockstep outcome
GRAPH_ONLY: dict[str, frozenset[str]] = {
    "pattern_generator": frozenset(
        {
            "cmd_vel_stamped",
            "wait_for_commands",
            "wait_for_modification",
            "plan_ahead",
            "modification_timeout",
            "markers_every",
        }
    ),
    "ik": frozenset({"require_footsteps"}),
    "swing_leg": frozenset(),
    "zmp_controller": frozenset(),
}
#: node parameters the loop takes as arguments of run_walk, not from a config file
LOOP_FLAGS: dict[tuple[str, str], str] = {
    ("zmp_controller", "controller"): "controller",
    ("swing_leg", "use_imu_tilt"): "use_imu_tilt",
    ("pattern_generator", "step_in_place"): "step_in_place",
}


# -- parsing --------------------------------------------------------------------------------


def parse_set(items: Iterable[str]) -> Overrides:
    """``["node.param=value", ...]`` → ``{node: {param: value}}``; values are YAML scalars or
    lists (``0.3``, ``none``, ``true``, ``[1.0, 0.0, 0.0]``). Later items win."""
    out: Overrides = {}
    for item in items:
        key, sep, raw = str(item).partition("=")
        key = key.strip()
        if not sep or not key or not raw.strip():
            raise ParameterError(f"--set {item!r}: expected NODE.PARAM=VALUE")
        node, param = split_key(key)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise ParameterError(f"--set {key}: value {raw!r} is not valid YAML") from exc
        if isinstance(value, dict) or value is None:
            raise ParameterError(f"--set {key}: value {raw!r} must be a scalar or a list")
        out.setdefault(node, {})[param] = value
    return out


def split_key(key: str) -> tuple[str, str]:
    """``"swing_leg.step_modification.min_norm"`` → ``("swing_leg", "step_modification.min_norm")``
    (``"/**.com_height"`` → ``("/**", "com_height")``)."""
    if key.startswith(SHARED + "."):
        node, param = SHARED, key[len(SHARED) + 1 :]
    else:
        node, _, param = key.partition(".")
    if not node or not param:
        raise ParameterError(f"--set {key!r}: expected NODE.PARAM (e.g. zmp_controller.q_e)")
    return node, param


def merge(*layers: Mapping[str, Mapping[str, Any]] | None) -> Overrides:
    """Later layers win, parameter by parameter."""
    out: Overrides = {}
    for layer in layers:
        for node, params in (layer or {}).items():
            out.setdefault(node, {}).update(copy.deepcopy(dict(params)))
    return {n: p for n, p in out.items() if p}


def flat(overrides: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """``{node: {param: v}}`` → ``{"node.param": v}`` (sorted; for run records)."""
    return {f"{n}.{k}": v for n in sorted(overrides) for k, v in sorted(overrides[n].items())}


# -- what each node declares -----------------------------------------------------------------


def _field_types(cls: type, prefix: str = "") -> dict[str, Any]:
    """Parameter name → annotated type of a (nested) parameter dataclass."""
    hints = typing.get_type_hints(cls)
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            out.update(_field_types(tp, f"{prefix}{f.name}."))
        else:
            out[prefix + f.name] = tp
    return out


@functools.cache
def node_parameter_classes() -> dict[str, tuple[tuple[type, str], ...]]:
    """The parameter dataclasses each node declares at start-up, with their prefixes.

    Imports the node modules (rclpy), so only the process that validates pays for it."""
    from sim_bridge.node import BridgeParams
    from sim_bridge.params import SimParams
    from walk_control.core.catch_step import CatchStepParams
    from walk_control.core.leg_ik import LegIKParams
    from walk_control.core.mpc import MpcParams
    from walk_control.core.orientation import OrientationParams
    from walk_control.core.pattern_generator import PatternParams
    from walk_control.core.preview_control import ControllerParams
    from walk_control.core.robot_frame import ArmSwingParams
    from walk_control.core.sole_height import SoleHeightParams
    from walk_control.core.sole_pitch import SolePitchParams
    from walk_control.core.stages import FeedbackParams
    from walk_control.core.step_modification import StepModificationParams
    from walk_control.core.swing_trajectory import SwingParams
    from walk_control.core.tipping import TippingParams
    from walk_control.core.velocity_command import VelocityCommandParams
    from walk_control.core.zmp_reference import ZmpParams
    from walk_control.nodes.ik import IkNodeParams
    from walk_control.nodes.pattern_generator import PatternNodeParams
    from walk_control.nodes.swing_leg import SwingNodeParams
    from walk_control.nodes.zmp_controller import ZmpNodeParams

    return {
        "sim_bridge": ((SimParams, ""), (BridgeParams, "")),
        "pattern_generator": (
            (PatternNodeParams, ""),
            (PatternParams, ""),
            (ZmpParams, "zmp."),
            (VelocityCommandParams, "cmd_limits."),
        ),
        "zmp_controller": (
            (ControllerParams, ""),
            (FeedbackParams, ""),
            (ZmpNodeParams, ""),
            (MpcParams, "mpc."),
        ),
        "swing_leg": (
            (SwingNodeParams, ""),
            (SwingParams, ""),
            (StepModificationParams, "step_modification."),
            (OrientationParams, "orientation."),
            (TippingParams, "tipping."),
            (CatchStepParams, "catch_step."),
            (SoleHeightParams, "sole_height."),
            (SolePitchParams, "sole_pitch."),
        ),
        "ik": ((IkNodeParams, ""), (LegIKParams, "leg_ik."), (ArmSwingParams, "arm_swing.")),
    }


@functools.cache
def declared_parameters(node: str) -> dict[str, Any]:
    """Every parameter name ``node`` declares → its type."""
    classes = node_parameter_classes()
    if node == SHARED:
        shared: dict[str, Any] = {}
        for n in NODES:
            shared.update({k: v for k, v in declared_parameters(n).items() if k in SHARED_KEYS})
        return shared
    if node not in classes:
        raise ParameterError(
            f"unknown node {node!r} in --set; nodes: {[*NODES, SHARED]}"
            + _suggest(node, [*NODES, SHARED])
        )
    out: dict[str, Any] = {}
    for cls, prefix in classes[node]:
        out.update(_field_types(cls, prefix))
    return out


def _suggest(word: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(options), n=3, cutoff=0.6)
    return f" (did you mean {', '.join(close)}?)" if close else ""


def _coerce(key: str, value: Any, tp: Any) -> Any:
    """YAML gives ``1`` for ``1.0``; ROS refuses an integer for a double parameter."""
    origin = typing.get_origin(tp)
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if origin is tuple or (isinstance(tp, types.GenericAlias) and origin is tuple):
        if not isinstance(value, list | tuple):
            raise ParameterError(f"--set {key}: must be a list, got {value!r}")
        args = typing.get_args(tp)
        if args and args[0] is float:
            if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
                raise ParameterError(f"--set {key}: must be a list of numbers, got {value!r}")
            return [float(v) for v in value]
        return list(value)
    return value


# -- node views and validation ---------------------------------------------------------------


def config_sections(config_dir: str | Path = CONFIG_DIR) -> dict[str, dict[str, dict[str, Any]]]:
    """``{file: {section: {param: value}}}`` of the loop's config files (flat ROS names)."""
    return {name: load_file(Path(config_dir) / name) for name in CONFIG_FILES}


def node_view(
    node: str, overrides: Overrides, config_dir: str | Path = CONFIG_DIR
) -> dict[str, Any]:
    """The parameters ``node`` gets in the graph: ``/**`` and its sections of every config
    file (the IK node also the ``leg_ik``/``arm_swing`` sections, prefixed, as
    ``walk_control.nodes.ik`` does), then ``/**`` and its own overrides."""
    files = config_sections(config_dir)
    view: dict[str, Any] = {}
    for sections in files.values():
        view.update(sections.get(SHARED, {}))
    for sections in files.values():
        view.update(sections.get(node, {}))
    if node == "ik":
        kin = files["kinematics.yaml"]
        for section in ("leg_ik", "arm_swing"):
            for k, v in kin.get(section, {}).items():
                view.setdefault(f"{section}.{k}", v)
    view.update(overrides.get(SHARED, {}))
    view.update(overrides.get(node, {}))
    return view


def _culprits(node: str, overrides: Overrides, message: str) -> str:
    """The overridden ``NODE.PARAM`` names a validation message is about (else all)."""
    mine = {f"{n}.{k}": k for n in (node, SHARED) for k in overrides.get(n, {})}
    named = [full for full, k in mine.items() if k in message or k.split(".")[-1] in message]
    return ", ".join(named or mine)


def _check_loop_support(node: str, key: str, value: Any = None) -> None:
    if node == SHARED or node == "sim_bridge":
        return
    if key in SHARED_KEYS:
        raise ParameterError(
            f"--set {node}.{key}: a node-local copy of a shared value would make the nodes "
            f"disagree (the ROS-free loop has one); set /**.{key} instead"
        )
    in_loop = key.startswith(("leg_ik.", "arm_swing.")) or key in GRAPH_ONLY["ik"]
    if node == "ik" and not in_loop and not (key == "hip_yaw_from" and value == "stance"):
        raise ParameterError(
            f"--set ik.{key}: not modelled by the ROS-free loop (it always takes the shared "
            "HipYawPitch from the stance leg, as ik.hip_yaw_from=stance)"
        )


def validate(
    overrides: Mapping[str, Mapping[str, Any]], config_dir: str | Path = CONFIG_DIR
) -> Overrides:
    """Check names and values as the nodes would at start-up; returns the overrides with
    YAML integers given to float parameters turned into floats.

    Raises :class:`ParameterError` naming the offending ``NODE.PARAM``."""
    out: Overrides = {}
    for node, params in overrides.items():
        declared = declared_parameters(node)
        for key, value in params.items():
            if key not in declared:
                raise ParameterError(
                    f"--set {node}.{key}: node {node!r} has no parameter {key!r}"
                    + _suggest(key, declared)
                )
            _check_loop_support(node, key, value)
            out.setdefault(node, {})[key] = _coerce(f"{node}.{key}", value, declared[key])
    for node in NODES:
        if not (out.get(node) or out.get(SHARED)):
            continue
        view = node_view(node, out, config_dir)
        try:
            for cls, prefix in node_parameter_classes()[node]:
                if cls.__name__ == "SimParams":  # nested sections: the bridge's own builder
                    from sim_bridge.params import sim_params_from_mapping

                    sim_params_from_mapping(view, str(config_dir))
                else:
                    from_mapping(cls, view, source=str(config_dir), prefix=prefix)
        except ParameterError as exc:
            raise ParameterError(f"--set {_culprits(node, out, str(exc))}: {exc}") from exc
    build_loop_config(out, config_dir)  # the loop's loaders: the same checks once more
    return out


# -- the ROS-free loop's parameters ----------------------------------------------------------


@dataclass(frozen=True)
class LoopConfig:
    """Everything :func:`walk_control.walk_loop.run_walk` takes, built by the loop's loaders."""

    sim: Any  # sim_bridge.params.SimParams
    controller: Any  # ControllerParams
    feedback: Any  # FeedbackParams
    planner: Any  # WalkParams (its modification.enabled: Fig. 5.5 on/off)
    command: Any  # VelocityCommandParams (the pattern generator node's command filter)
    leg_ik: Any  # LegIKParams
    arm_swing: Any  # ArmSwingParams
    mpc: Any  # MpcParams
    controller_kind: str  # zmp_controller's controller: preview | mpc
    use_imu_tilt: bool
    step_in_place: bool

    @property
    def modification(self) -> bool:
        """Fig. 5.5 (preview) or footstep adaptation (MPC) on: ``swing_leg``'s
        ``step_modification.enabled``."""
        return bool(self.planner.modification.enabled)


def _route(node: str, key: str, sim_keys: frozenset[str]) -> list[tuple[str, str, str]]:
    """(file, section, key) that the loop's loader reads for a node parameter."""
    if node == SHARED:
        routes = [("controller.yaml", SHARED, key)]
        if key in sim_keys:  # the bridge declares it too: /** reaches it in the graph
            routes.append(("sim.yaml", "sim_bridge", key))
        return routes
    if node == "sim_bridge":
        return [("sim.yaml", "sim_bridge", key)] if key in sim_keys else []
    if node == "zmp_controller":
        if (node, key) in LOOP_FLAGS or key in GRAPH_ONLY[node]:
            return []
        if key.startswith("mpc."):
            return [("mpc.yaml", "zmp_controller", key)]
        return [("controller.yaml", "zmp_controller", key)]
    if node in ("pattern_generator", "swing_leg"):
        if key in GRAPH_ONLY[node] or (node, key) in LOOP_FLAGS:
            return []
        return [("walk.yaml", node, key)]
    if node == "ik":
        section, _, rest = key.partition(".")
        return [("kinematics.yaml", section, rest)] if section in ("leg_ik", "arm_swing") else []
    raise ParameterError(f"unknown node {node!r}")


def _node_flag(node: str, key: str, overrides: Overrides, config_dir: str | Path) -> Any:
    """A node parameter the loop takes as an argument: override, else config, else default."""
    view = node_view(node, overrides, config_dir)
    for cls, prefix in node_parameter_classes()[node]:
        if key in {prefix + f.name for f in dataclasses.fields(cls)}:
            return getattr(from_mapping(cls, view, prefix=prefix), key[len(prefix) :])
    raise ParameterError(f"{node} declares no {key!r}")  # pragma: no cover - table is fixed


@functools.cache
def default_controller(config_dir: str | Path = CONFIG_DIR) -> str:
    """``zmp_controller``'s ``controller`` when no override sets it (config, else default)."""
    return str(_node_flag("zmp_controller", "controller", {}, config_dir))


def build_loop_config(
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    config_dir: str | Path = CONFIG_DIR,
) -> LoopConfig:
    """The loop's parameters: the config files with the overrides written into the sections
    the loop reads, loaded by the loop's own loaders (their validation, their errors)."""
    from sim_bridge.params import load_sim_params, sim_param_keys
    from walk_control.bringup import _nested
    from walk_control.core.leg_ik import LegIKParams
    from walk_control.core.mpc import load_mpc_params
    from walk_control.core.preview_control import load_controller_params
    from walk_control.core.robot_frame import ArmSwingParams
    from walk_control.core.stages import load_feedback_params, load_walk_params
    from walk_control.core.velocity_command import VelocityCommandParams

    ov: Overrides = {n: dict(p) for n, p in (overrides or {}).items()}
    files = config_sections(config_dir)
    sim_keys = frozenset(sim_param_keys())
    for node, params in ov.items():
        for key, value in params.items():
            for fname, section, k in _route(node, key, sim_keys):
                files[fname].setdefault(section, {})[k] = value
    with tempfile.TemporaryDirectory(prefix="walk-experiment-config-") as tmp:
        paths = {}
        for fname, sections in files.items():
            doc = {s: {"ros__parameters": _nested(v)} for s, v in sections.items()}
            paths[fname] = Path(tmp) / fname
            paths[fname].write_text(yaml.safe_dump(doc, sort_keys=True))
        ctrl, walk, kin = paths["controller.yaml"], paths["walk.yaml"], paths["kinematics.yaml"]
        cfg = LoopConfig(
            sim=load_sim_params(paths["sim.yaml"]),
            controller=load_controller_params(ctrl),
            feedback=load_feedback_params(ctrl),
            planner=load_walk_params(walk, ctrl),
            command=VelocityCommandParams.from_file(walk),
            leg_ik=LegIKParams.from_file(kin),
            arm_swing=ArmSwingParams.from_file(kin),
            mpc=load_mpc_params(paths["mpc.yaml"], ctrl),
            controller_kind=str(_node_flag("zmp_controller", "controller", ov, config_dir)),
            use_imu_tilt=bool(_node_flag("swing_leg", "use_imu_tilt", ov, config_dir)),
            step_in_place=bool(_node_flag("pattern_generator", "step_in_place", ov, config_dir)),
        )
    return cfg


def config_digest(config_dir: str | Path = CONFIG_DIR) -> str:
    """Hash of the config files' parameters: part of every run's resume key."""
    text = json.dumps(config_sections(config_dir), sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]
