"""Parameter files in ROS 2 parameter-file format, read by the ROS-free core.

A file looks like::

    /**:                      # shared by every node
      ros__parameters:
        dt: 0.01
    zmp_controller:
      ros__parameters:
        preview_samples: 100

The same file serves ``--ros-args --params-file`` and :func:`load_section`, which
merges the ``/**`` section with the node's own (the node's keys win), exactly as
rclpy would. Failures are loud: the file and the key are named.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

SOURCE_CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"


def _installed_config_dirs() -> list[Path]:
    """``share/walk_control/config`` of this interpreter's prefix (pip) and the ament index."""
    dirs = [Path(sys.prefix) / "share" / "walk_control" / "config"]
    try:  # installed with colcon / ament
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory("walk_control")) / "config")
    except Exception:  # ament index absent or package not installed
        pass
    return dirs


def find_config_dir() -> Path:
    """The shipped ``config/``: the source tree's, else an installed ``share/walk_control``."""
    if SOURCE_CONFIG_DIR.is_dir():
        return SOURCE_CONFIG_DIR
    for path in _installed_config_dirs():
        if path.is_dir():
            return path
    return SOURCE_CONFIG_DIR  # absent: loaders name this path in their error


#: ``config/`` of a source checkout or of an installed package (``pip``, ``colcon``).
CONFIG_DIR = find_config_dir()


class ParameterError(ValueError):
    """A parameter file or value is invalid; the message names the file/parameter and rule."""


def config_path(name: str) -> Path:
    """Path of a shipped parameter file, e.g. ``config_path("controller.yaml")``.

    Looks in the source tree first, then in an installed ``share/walk_control/config``.
    """
    candidates = [SOURCE_CONFIG_DIR / name, *(d / name for d in _installed_config_dirs())]
    for path in candidates:
        if path.is_file():
            return path
    raise ParameterError(f"parameter file {name!r} not found (looked in {candidates})")


def load_file(path: str | Path) -> dict[str, Any]:
    """Load a ROS parameter file as a dict ``{node_name: {param: value}}``."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError as exc:
        raise ParameterError(f"{path}: parameter file does not exist") from exc
    except yaml.YAMLError as exc:
        raise ParameterError(f"{path}: not valid YAML: {exc}") from exc
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ParameterError(f"{path}: top level must map node names to sections")
    out: dict[str, Any] = {}
    for node, section in raw.items():
        if not isinstance(section, dict) or "ros__parameters" not in section:
            raise ParameterError(f"{path}: section {node!r} has no 'ros__parameters' key")
        params = section["ros__parameters"] or {}
        if not isinstance(params, dict):
            raise ParameterError(f"{path}: {node}.ros__parameters must be a mapping")
        out[str(node)] = _flatten(params)
    return out


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """ROS nests parameter names with dots: ``{a: {b: 1}}`` is parameter ``a.b``."""
    out: dict[str, Any] = {}
    for key, value in d.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def load_section(path: str | Path, node: str) -> dict[str, Any]:
    """Parameters that node ``node`` gets from ``path``: ``/**`` merged with its own section."""
    sections = load_file(path)
    merged: dict[str, Any] = {}
    merged.update(sections.get("/**", {}))
    merged.update(sections.get(node, {}))
    merged.update(sections.get("/" + node, {}))
    return merged


def _is_float_type(tp: Any) -> bool:
    return tp is float or tp == "float"


def from_mapping(
    cls: type[T],
    values: Mapping[str, Any],
    *,
    source: str = "parameters",
    prefix: str = "",
    strict: bool = False,
) -> T:
    """Build frozen dataclass ``cls`` from ``values`` (keys ``prefix + field``).

    Ints are accepted for float fields, lists for tuple fields. With ``strict``, keys with the
    prefix that are not fields raise. The dataclass's own ``__post_init__`` validates values.
    """
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    field_names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        key = prefix + f.name
        if key not in values:
            continue
        value = values[key]
        tp = hints.get(f.name)
        origin = typing.get_origin(tp)
        if tp is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif origin is tuple or (isinstance(tp, types.GenericAlias) and origin is tuple):
            if not isinstance(value, list | tuple):
                raise ParameterError(f"{source}: {key} must be a list, got {value!r}")
            args = typing.get_args(tp)
            if args and args[0] is float:
                value = tuple(float(v) for v in value)
            else:
                value = tuple(value)
        kwargs[f.name] = value
    if strict:
        unknown = [
            k for k in values if k.startswith(prefix) and k[len(prefix) :] not in field_names
        ]
        if unknown:
            raise ParameterError(
                f"{source}: unknown parameter(s) {sorted(unknown)} for {cls.__name__}; "
                f"known: {sorted(prefix + n for n in field_names)}"
            )
    try:
        obj = cls(**kwargs)
    except ParameterError:
        raise
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{source}: {exc}") from exc
    check_ranges(obj, source=source, prefix=prefix)
    return obj


def check_ranges(obj: Any, *, source: str = "parameters", prefix: str = "") -> None:
    """Every field with ``metadata["range"] = (lo, hi)`` (the physical range the ROS
    descriptor also carries) holds a value in it — scalars and each entry of a tuple.
    The same rule at start-up (files, ``-p``) and at run time (``ros2 param set``)."""
    for f in dataclasses.fields(obj):
        rng = (f.metadata or {}).get("range")
        if rng is None:
            continue
        lo, hi = rng
        value = getattr(obj, f.name)
        for v in value if isinstance(value, tuple) else (value,):
            if isinstance(v, bool) or not isinstance(v, int | float):
                continue  # the type is the dataclass's own check
            if not (lo <= v <= hi):
                raise ParameterError(
                    f"{source}: {prefix}{f.name} must be in [{lo}, {hi}], got {value!r}"
                )


def require_positive(name: str, value: float) -> None:
    """Raise unless ``value`` is a finite number > 0 (NaN fails: written as ``not (v > 0)``)."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or not (value > 0)
    ):
        raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")


def require_nonnegative(name: str, value: float) -> None:
    """Raise unless ``value`` is a finite number >= 0."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or not (value >= 0)
    ):
        raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")


def require_in_range(name: str, value: float, lo: float, hi: float, unit: str = "") -> None:
    """Raise unless ``value`` is a finite number in ``[lo, hi]`` (a physical range)."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or not (lo <= value <= hi)
    ):
        u = f" {unit}" if unit else ""
        raise ParameterError(f"{name} must be in [{lo}, {hi}]{u}, got {value!r}")


def require_int_at_least(name: str, value: int, lo: int) -> None:
    """Raise unless ``value`` is an int >= ``lo``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ParameterError(f"{name} must be an integer >= {lo}, got {value!r}")


def all_finite(*arrays: Any) -> bool:
    """Whether every value of the float arrays is finite, for the hot paths: one float sum
    (a NaN or an inf makes it non-finite) instead of a numpy call per array; the exact check
    only when the sum is not finite (finite values that overflow)."""
    total = 0.0
    for a in arrays:
        total += sum(a.ravel().tolist())
    if math.isfinite(total):
        return True
    import numpy as np

    return all(bool(np.isfinite(a).all()) for a in arrays)


def require_finite(name: str, value: Any) -> None:
    """Raise unless every entry of ``value`` (scalar or sequence) is a finite number."""
    import numpy as np

    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be numeric, got {value!r}") from exc
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {value!r}")


def walk_section(
    path: str | Path | None, controller_path: str | Path | None, section: str
) -> dict[str, object]:
    """A section of ``config/walk.yaml`` over the shared values: ``/**`` of controller.yaml,
    then ``/**`` and ``section`` of walk.yaml (later keys win; one dict, flattened keys)."""
    ctrl = load_file(controller_path or config_path("controller.yaml"))
    walk = load_file(path or config_path("walk.yaml"))
    values: dict[str, object] = {}
    values.update(ctrl.get("/**", {}))
    values.update(walk.get("/**", {}))
    values.update(walk.get(section, {}))
    return values
