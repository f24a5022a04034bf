"""One BLAS thread per walk process, set where a process starts, never by an import."""

from __future__ import annotations

import os
import subprocess
import sys

from walk_control.bringup import Graph
from walk_control.process import BLAS_THREAD_VARS, single_blas_thread

CLEAN = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARS}


def _python(code: str, env: dict[str, str] | None = None) -> str:
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env or CLEAN
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip()


def test_imports_leave_the_environment_alone() -> None:
    """Importing the node and simulator packages (and a node module) sets no BLAS variable."""
    code = (
        "import os, walk_control.nodes, sim_bridge, walk_control.nodes.common\n"
        f"print(sorted(v for v in {BLAS_THREAD_VARS!r} if v in os.environ))"
    )
    assert _python(code) == "[]"


def test_single_blas_thread_before_numpy_means_no_pool() -> None:
    """Set before numpy: numpy's import starts no BLAS worker thread (one thread in all)."""
    code = (
        "import os\n"
        "from walk_control.process import single_blas_thread\n"
        "single_blas_thread()\n"
        "import numpy\n"
        "print(os.environ['OPENBLAS_NUM_THREADS'], len(os.listdir('/proc/self/task')))"
    )
    assert _python(code) == "1 1"


def test_explicit_setting_wins() -> None:
    env = single_blas_thread({"OMP_NUM_THREADS": "4"})
    assert env == {"OMP_NUM_THREADS": "4", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def test_bringup_child_environment(monkeypatch) -> None:
    """A node the bring-up starts gets one BLAS thread, unless the parent chose otherwise."""
    for var in BLAS_THREAD_VARS:
        monkeypatch.delenv(var, raising=False)
    env = Graph(domain_id=1).env()
    assert all(env[v] == "1" for v in BLAS_THREAD_VARS)
    assert not any(v in os.environ for v in BLAS_THREAD_VARS)  # the parent's is untouched
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    assert Graph(domain_id=1).env()["OPENBLAS_NUM_THREADS"] == "2"


def test_cli_sets_it_before_numpy() -> None:
    """``nao-walk``: importing the CLI loads no numpy; its ``main`` sets one BLAS thread."""
    code = (
        "import os, sys\n"
        "from walk_control import cli\n"
        "assert 'numpy' not in sys.modules\n"
        "cli.main([])\n"  # prints the help, returns 2
        "print(os.environ['OPENBLAS_NUM_THREADS'])"
    )
    assert _python(code).splitlines()[-1] == "1"


def test_node_executable_sets_it_before_the_node_imports_numpy(tmp_path) -> None:
    """A node executable (setup.py's console script) sets it, then imports the node: the node's
    numpy starts no BLAS pool. The graph's entry is swapped for a probe that reports it."""
    (tmp_path / "probe_node.py").write_text(
        "import os\n"
        "def main():\n"
        "    import numpy\n"
        "    print(os.environ['OPENBLAS_NUM_THREADS'], len(os.listdir('/proc/self/task')))\n"
    )
    code = (
        "import sys, types\n"
        "import walk_control.process as process\n"
        "assert 'numpy' not in sys.modules\n"
        "fake = types.ModuleType('walk_control.bringup')\n"
        "fake.WALK_NODES = (('ik', 'probe_node:main'),)\n"
        "sys.modules['walk_control.bringup'] = fake\n"
        "sys.exit(process.ik())"
    )
    env = {**CLEAN, "PYTHONPATH": str(tmp_path)}
    assert _python(code, env) == "1 1"
