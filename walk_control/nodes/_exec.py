"""Run a node's ``main`` as a process: ``python -m walk_control.nodes._exec MODULE:FUNC [ARGS]``.

What an installed console script (``lib/walk_control/<exe>``) does, without needing one:
``sys.argv`` becomes ``[MODULE:FUNC, ARGS...]`` (so rclpy sees the ``--ros-args``) and the
exit code is ``FUNC()``'s. Used by :mod:`walk_control.bringup`.
"""

from __future__ import annotations

import importlib
import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or ":" not in argv[0]:
        print("usage: python -m walk_control.nodes._exec MODULE:FUNC [--ros-args ...]")
        return 2
    mod_name, _, func_name = argv[0].partition(":")
    func = getattr(importlib.import_module(mod_name), func_name)
    sys.argv = argv
    return int(func() or 0)


if __name__ == "__main__":
    sys.exit(main())
