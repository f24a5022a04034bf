"""The load-bearing split: the core is ROS-free."""

import subprocess
import sys


def test_core_does_not_import_rclpy() -> None:
    """Importing every core module leaves rclpy out of sys.modules."""
    code = (
        "import pkgutil, importlib, sys, walk_control.core as c\n"
        "for m in pkgutil.iter_modules(c.__path__):\n"
        "    importlib.import_module('walk_control.core.' + m.name)\n"
        "bad = [m for m in sys.modules if m.startswith('rclpy')]\n"
        "print(sorted(bad)); sys.exit(1 if bad else 0)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    print(out.stdout, out.stderr)
    assert out.returncode == 0
