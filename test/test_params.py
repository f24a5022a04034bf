"""ROS parameter-file loading: merging, flattening, loud failures."""

from dataclasses import dataclass
from pathlib import Path

import pytest

from walk_control.core.params import ParameterError, from_mapping, load_section, require_positive


@dataclass(frozen=True)
class _P:
    dt: float = 0.01
    n: int = 3
    w: tuple[float, ...] = (1.0, 2.0)

    def __post_init__(self) -> None:
        require_positive("dt", self.dt)


def test_section_merge_and_flatten(tmp_path: Path) -> None:
    """`/**` is shared, the node's own keys win, nested keys become dotted names."""
    f = tmp_path / "p.yaml"
    f.write_text(
        "/**:\n  ros__parameters:\n    dt: 0.02\n    n: 1\n"
        "node:\n  ros__parameters:\n    n: 5\n    sub:\n      k: 2\n"
    )
    sec = load_section(f, "node")
    assert sec == {"dt": 0.02, "n": 5, "sub.k": 2}
    p = from_mapping(_P, {"dt": 1, "w": [3, 4]})
    assert p.dt == 1.0 and isinstance(p.dt, float) and p.w == (3.0, 4.0)


def test_loud_failures(tmp_path: Path) -> None:
    """Missing file, bad structure, unknown key and bad value are named."""
    with pytest.raises(ParameterError, match="does not exist"):
        load_section(tmp_path / "nope.yaml", "x")
    f = tmp_path / "bad.yaml"
    f.write_text("node:\n  dt: 1\n")
    with pytest.raises(ParameterError, match="ros__parameters"):
        load_section(f, "node")
    with pytest.raises(ParameterError, match="unknown parameter"):
        from_mapping(_P, {"dtt": 1.0}, strict=True)
    with pytest.raises(ParameterError, match="dt must be"):
        from_mapping(_P, {"dt": float("nan")})
