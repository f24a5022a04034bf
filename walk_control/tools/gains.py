"""``nao-walk gains``: print the controller design (gains) as JSON.

Keys: ``G_I`` (number), ``G_x`` (3), ``G_d`` (N, ``G_d[0] = G_d,1``), ``L`` (3×2, rows = state),
``G_e`` (rows ``[t0, g1, g2, g3]`` for ``t0 = 2..N+1``), plus ``params``, ``spectral_radius``
and ``observer_spectral_radius``. Exit code 2 and a message naming the parameter on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from walk_control.core.params import ParameterError
from walk_control.core.preview_control import design, load_controller_params

# option -> (ControllerParams field, type)
_OVERRIDES: dict[str, tuple[str, type]] = {
    "--dt": ("dt", float),
    "--com-height": ("com_height", float),
    "--gravity": ("gravity", float),
    "--N": ("preview_samples", int),
    "--q-e": ("q_e", float),
    "--q-x": ("q_x", float),
    "--r": ("r", float),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--params", type=Path, default=None, help="parameter file (default config/controller.yaml)"
    )
    for opt, (field, tp) in _OVERRIDES.items():
        parser.add_argument(opt, dest=field, type=tp, default=None, help=f"override {field}")
    parser.add_argument("--indent", type=int, default=None, help="pretty-print JSON")


def run(args: argparse.Namespace) -> int:
    overrides = {
        field: getattr(args, field)
        for field, _ in _OVERRIDES.values()
        if getattr(args, field) is not None
    }
    try:
        d = design(load_controller_params(args.params, overrides))
    except ParameterError as exc:
        print(f"nao-walk gains: {exc}", file=sys.stderr)
        return 2
    out = d.to_dict()
    out["params"] = dict(d.params.__dict__)
    out["spectral_radius"] = d.spectral_radius
    out["observer_spectral_radius"] = d.observer_spectral_radius
    print(json.dumps(out, indent=args.indent))
    return 0
