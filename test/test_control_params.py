"""Controller parameters: shipped file = reference design, bad values named and rejected."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from walk_control.core.params import ParameterError, config_path, load_file
from walk_control.core.preview_control import (
    ControllerParams,
    design,
    load_controller_params,
)


def test_shipped_file_is_reference_design() -> None:
    """config/controller.yaml holds the reference values; shared values sit in `/**`."""
    p = load_controller_params()
    print(p)
    assert p == ControllerParams()
    assert (p.dt, p.com_height, p.gravity, p.preview_samples) == (0.01, 0.26, 9.8, 100)
    assert (p.q_e, p.q_x, p.r) == (10.0, 1e-10, 1e-10)
    sections = load_file(config_path("controller.yaml"))
    # measurement_delay: the observer's and the swing leg's tipping observer's shared lag
    shared = {"dt", "com_height", "gravity", "preview_samples", "measurement_delay"}
    assert set(sections["/**"]) == shared
    assert {"q_e", "q_x", "r", "observer_q", "observer_r"} <= set(sections["zmp_controller"])


def test_overrides_and_file(tmp_path: Path) -> None:
    """Node section wins over `/**`; overrides win over the file; unknown overrides raise."""
    f = tmp_path / "c.yaml"
    f.write_text(
        "/**:\n  ros__parameters:\n    dt: 0.02\n    preview_samples: 30\n    other_node_key: 1\n"
        "zmp_controller:\n  ros__parameters:\n    preview_samples: 40\n    q_e: 1\n"
    )
    p = load_controller_params(f, {"r": 1e-6})
    print(p)
    assert (p.dt, p.preview_samples, p.q_e, p.r) == (0.02, 40, 1.0, 1e-6)
    with pytest.raises(ParameterError, match="unknown"):
        load_controller_params(f, {"q_ee": 1.0})


@pytest.mark.parametrize(
    ("field", "value", "rule"),
    [
        ("dt", 0.0, "dt must be a finite number > 0"),
        ("dt", -0.01, "dt must be a finite number > 0"),
        ("dt", math.nan, "dt must be a finite number > 0"),
        ("com_height", 0.0, "com_height must be a finite number > 0"),
        ("com_height", math.inf, "com_height must be a finite number > 0"),
        ("gravity", -9.8, "gravity must be"),
        ("preview_samples", 0, "preview_samples must be an integer >= 1"),
        ("preview_samples", 2.5, "preview_samples must be an integer"),
        ("q_e", -1.0, "q_e must be a finite number > 0"),
        ("q_e", math.nan, "q_e must be"),
        ("q_x", -1e-10, "q_x must be a finite number >= 0"),
        ("q_x", math.inf, "q_x must be"),
        ("r", 0.0, "r must be a finite number > 0"),
        ("r", math.nan, "r must be"),
        ("q_x_full", (1.0, 2.0), "q_x_full must be empty or have 9 entries"),
        ("q_x_full", (0, 1, 0, 0, 0, 0, 0, 0, 0), "q_x_full must be symmetric"),
        ("q_x_full", (-1, 0, 0, 0, 0, 0, 0, 0, 0), "q_x_full must be positive semi-definite"),
        ("observer_q", (1.0, 1.0), "observer_q must have 3"),
        ("observer_q", (1.0, math.nan, 1.0), "observer_q entries must be finite"),
        ("observer_r", (1.0, 0.0), "observer_r must be positive definite"),
        ("observer_r", (1.0, 1.0, 1.0), "observer_r must have 2"),
    ],
)
def test_bad_values_raise_naming_rule(field: str, value: object, rule: str) -> None:
    """Each invalid value raises ParameterError (a ValueError) naming parameter and rule."""
    with pytest.raises(ParameterError, match=rule) as info:
        ControllerParams(**{field: value})
    print(f"{field}={value!r}: {info.value}")
    assert isinstance(info.value, ValueError)


def test_bad_file_value_names_file(tmp_path: Path) -> None:
    """A bad value in a file is reported with the file and the rule; lists must be lists."""
    f = tmp_path / "bad.yaml"
    f.write_text("zmp_controller:\n  ros__parameters:\n    r: -1.0\n")
    with pytest.raises(ParameterError, match=r"bad.yaml.*r must be a finite number > 0"):
        load_controller_params(f)
    f.write_text("zmp_controller:\n  ros__parameters:\n    observer_q: 1.0\n")
    with pytest.raises(ParameterError, match="observer_q must be a list"):
        load_controller_params(f)


def test_params_frozen_and_design_diagonal_observer_weights() -> None:
    """Parameters are frozen; diagonal and full observer weights give the same L."""
    p = ControllerParams(preview_samples=10)
    with pytest.raises(AttributeError):
        p.dt = 0.02  # type: ignore[misc]
    full = p.replace(observer_q=(1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0), observer_r=(1.0, 0, 0, 1.0))
    assert (design(p).L == design(full).L).all()
