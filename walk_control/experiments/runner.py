"""Run an experiment's tasks on a process pool (default) or a Ray cluster, resumably.

- Executors: :class:`ProcessExecutor` (``concurrent.futures``, spawned workers, ``--jobs``) or
  :class:`RayExecutor` (``ray.init(address=...)``, or a local instance); no scheduling of our
  own beyond keeping a few more runs in flight than there are workers, so that runs a search
  no longer wants can still be dropped before they start.
- Resume: every finished run is one line of ``runs.jsonl`` keyed by its full parameter set,
  seed and the config files' digest (:meth:`RunSpec.key`); on start the store is read and
  wanted runs already in it are not run again (runs that ended in an error are).
- Progress: a tqdm bar with runs done (of an estimate that searches refine), falls, errors
  and the ETA.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import logging
import math
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from walk_control.experiments.overrides import (
    LoopConfig,
    build_loop_config,
    config_digest,
    flat,
)
from walk_control.experiments.search import Task
from walk_control.experiments.trial import RunSpec, run_trial
from walk_control.process import die_with_parent

_LOG = logging.getLogger(__name__)


def _run(spec: RunSpec, cfg: LoopConfig) -> dict[str, Any]:
    """Worker entry point (module level: picklable by multiprocessing and Ray)."""
    return run_trial(spec, cfg)


# -- executors -------------------------------------------------------------------------------


class ProcessExecutor:
    """Runs on this machine: one spawned worker process per job."""

    name = "processes"

    def __init__(self, jobs: int | None = None) -> None:
        self.jobs = max(1, int(jobs or os.cpu_count() or 1))
        # a worker dies with this process (also a SIGKILLed one): PR_SET_PDEATHSIG
        self.pool = cf.ProcessPoolExecutor(
            max_workers=self.jobs,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=die_with_parent,
            initargs=(os.getpid(),),
        )

    @property
    def capacity(self) -> int:
        return self.jobs + 1

    def submit(self, spec: RunSpec, cfg: LoopConfig) -> Any:
        return self.pool.submit(_run, spec, cfg)

    def wait(self, handles: Sequence[Any], timeout: float) -> list[Any]:
        done, _ = cf.wait(handles, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return list(done)

    def result(self, handle: Any) -> dict[str, Any]:
        return handle.result()

    def cancel(self, handle: Any) -> bool:
        return handle.cancel()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


#: [s] How long ``--executor ray`` keeps trying to start (or reach) Ray before it gives up.
#: Ray's own start-up waits are fixed (the raylet's registration 30 s, the GCS port 30 s):
#: on a loaded machine (load 19 on 2 cores) one attempt can run out of them.
RAY_START_TIMEOUT = 300.0


class ExecutorStartError(RuntimeError):
    """The executor could not be started (the message says why and what to change)."""


def _ray_init(ray: Any, start_timeout: float, **kwargs: Any) -> int:
    """``ray.init(**kwargs)``, tried again until ``start_timeout`` [s] has passed; returns the
    number of attempts. Raises :class:`ExecutorStartError` naming the timeout, the load and
    Ray's last error."""
    if not (math.isfinite(start_timeout) and start_timeout > 0):
        raise ValueError(f"Ray start timeout must be finite and > 0 s, got {start_timeout}")
    # Ray's wait for its GCS port is the one of its start-up waits it lets us set
    os.environ.setdefault("RAY_gcs_server_port_wait_time_s", str(math.ceil(start_timeout)))
    deadline = time.monotonic() + start_timeout
    attempt = 0
    while True:
        attempt += 1
        try:
            ray.init(**kwargs)
            return attempt
        except (TypeError, ValueError):  # our arguments: trying again will not help
            raise
        except Exception as exc:
            last = f"{type(exc).__name__}: {exc}".rstrip(".")
            try:
                ray.shutdown()  # what the failed attempt started
            except Exception:
                pass
        left = deadline - time.monotonic()
        if left <= 0:
            load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
            address = kwargs.get("address")
            where = f"the Ray cluster at {address}" if address else "a local Ray instance"
            raise ExecutorStartError(
                f"could not start {where} within {start_timeout:g} s ({attempt} attempt(s), "
                f"load average {load:.1f}); last error: {last}. Give it longer with "
                "--ray-start-timeout, or run with --executor processes."
            )
        _LOG.warning("Ray start-up attempt %d failed (%s); trying again", attempt, last)
        time.sleep(min(1.0, left))


class RayExecutor:
    """Runs as Ray tasks: on the cluster at ``address``, else on a local instance with
    ``jobs`` CPUs. The workers need this package importable (installed on every node).
    ``start_timeout`` [s]: how long to keep trying to start or reach Ray (:func:`_ray_init`)."""

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        jobs: int | None = None,
        start_timeout: float = RAY_START_TIMEOUT,
    ) -> None:
        import ray

        self.ray = ray
        self.owned = False
        self.start_attempts = 0
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address:
                kwargs["address"] = address
            else:
                kwargs["num_cpus"] = max(1, int(jobs or os.cpu_count() or 1))
                kwargs["object_store_memory"] = 200 * 1024**2
            self.start_attempts = _ray_init(ray, start_timeout, **kwargs)
            self.owned = True
        self.remote = ray.remote(num_cpus=1)(_run)
        self.cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))

    @property
    def capacity(self) -> int:
        return self.cpus + 1

    def submit(self, spec: RunSpec, cfg: LoopConfig) -> Any:
        return self.remote.remote(spec, cfg)

    def wait(self, handles: Sequence[Any], timeout: float) -> list[Any]:
        refs = list(handles)
        ready, rest = self.ray.wait(refs, num_returns=1, timeout=timeout)
        if ready and rest:
            more, _ = self.ray.wait(rest, num_returns=len(rest), timeout=0)
            ready += more
        return ready

    def result(self, handle: Any) -> dict[str, Any]:
        return self.ray.get(handle)

    def cancel(self, handle: Any) -> bool:
        try:
            self.ray.cancel(handle)
        except Exception:  # already finished or running: nothing to cancel
            return False
        return True

    def close(self) -> None:
        if self.owned:
            self.ray.shutdown()


def make_executor(
    kind: str,
    jobs: int | None = None,
    address: str | None = None,
    start_timeout: float = RAY_START_TIMEOUT,
) -> Any:
    if kind == "processes":
        return ProcessExecutor(jobs)
    if kind == "ray":
        return RayExecutor(address, jobs, start_timeout)
    raise ValueError(f"executor must be 'processes' or 'ray', got {kind!r}")


# -- the store -------------------------------------------------------------------------------


class RunStore:
    """``runs.jsonl`` (one record per line, appended and flushed per run) and ``traces/``."""

    def __init__(self, out_dir: str | Path) -> None:
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "traces").mkdir(exist_ok=True)
        self.path = self.dir / "runs.jsonl"
        self.records: dict[str, dict[str, Any]] = {}
        if self.path.exists():
            for n, line in enumerate(self.path.read_text().splitlines(), 1):
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:  # a line cut by an interrupt: run it again
                    _LOG.warning("%s:%d: unreadable line skipped", self.path, n)
                    continue
                if rec.get("error") is None and "key" in rec:
                    self.records[rec["key"]] = rec
        self.resumed = len(self.records)
        if self.path.exists() and not self.path.read_bytes().endswith(b"\n"):
            with self.path.open("a") as fh:  # a line cut by an interrupt: end it
                fh.write("\n")

    def get(self, key: str) -> dict[str, Any] | None:
        return self.records.get(key)

    def add(
        self, key: str, spec: RunSpec, record: dict[str, Any], trace: dict[str, np.ndarray]
    ) -> dict[str, Any]:
        full = {
            "key": key,
            **record,
            "speed": list(spec.speed),
            "duration": spec.duration,
            "push_time": spec.event_time,
            "overrides": flat(spec.overrides),
        }
        with self.path.open("a") as fh:
            fh.write(json.dumps(full, default=_json_default) + "\n")
            fh.flush()
        if trace:
            np.savez_compressed(self.dir / "traces" / f"{key}.npz", **trace)
        if record.get("error") is None:
            self.records[key] = full
        return full

    def trace(self, key: str) -> dict[str, np.ndarray] | None:
        path = self.dir / "traces" / f"{key}.npz"
        if not path.exists():
            return None
        with np.load(path) as data:
            return {k: data[k] for k in data.files}


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj)}")


# -- the loop --------------------------------------------------------------------------------


class Progress:
    """tqdm bar: runs done of an estimated total, falls, errors, ETA."""

    def __init__(self, name: str, enabled: bool = True) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(desc=name, unit="run", total=0, dynamic_ncols=True, smoothing=0.1)
        self.falls = 0
        self.errors = 0
        self.resumed = 0

    def update(self, record: dict[str, Any], resumed: bool = False) -> None:
        self.falls += bool(record.get("fell"))
        self.errors += record.get("error") is not None
        self.resumed += resumed
        if self.bar is not None:
            self.bar.total = max(self.bar.total or 0, self.bar.n + 1)
            self.bar.set_postfix(falls=self.falls, errors=self.errors, resumed=self.resumed)
            self.bar.update(1)

    def set_total(self, total: int) -> None:
        if self.bar is not None and total != self.bar.total:
            self.bar.total = max(total, self.bar.n)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_tasks(
    tasks: Sequence[Task],
    store: RunStore,
    executor: Any,
    *,
    name: str = "experiment",
    progress: bool = True,
    config: Callable[[RunSpec], LoopConfig] | None = None,
    poll: float = 0.5,
) -> dict[str, Any]:
    """Drive ``tasks`` to completion; returns ``{"specs": {key: spec}, "ran": n, ...}``.

    Runs already in ``store`` are fed back without running. A run that raises in the worker
    comes back as a record with ``error`` (counted; a search treats it as not survived)."""
    digest = config_digest()
    cfg_cache: dict[str, LoopConfig] = {}

    def cfg_for(spec: RunSpec) -> LoopConfig:
        k = json.dumps(spec.overrides, sort_keys=True)
        if k not in cfg_cache:
            cfg_cache[k] = config(spec) if config else build_loop_config(spec.overrides)
        return cfg_cache[k]

    specs: dict[str, RunSpec] = {}
    fed: dict[int, set[tuple[str, str, int]]] = {id(t): set() for t in tasks}
    results: dict[str, dict[str, Any]] = {}
    inflight: dict[str, Any] = {}
    bar = Progress(name, progress)
    ran = cancelled = 0
    t0 = time.perf_counter()

    def remaining() -> int:
        return sum(t.remaining_estimate() for t in tasks if not t.done)

    def feed_known() -> list[RunSpec]:
        """Feed every wanted run whose result is known; return the still missing ones."""
        while True:
            missing: dict[str, RunSpec] = {}
            changed = False
            for task in tasks:
                if task.done:
                    continue
                for spec in task.wanted():
                    key = spec.key(digest)
                    specs.setdefault(key, spec)
                    rec = results.get(key)
                    if rec is None and (old := store.get(key)) is not None:
                        rec = results[key] = old
                        bar.update(old, resumed=True)
                    if rec is not None:
                        # two arms may share a run (same parameters): feed each of them
                        tag = (key, spec.arm, spec.index)
                        if tag not in fed[id(task)]:
                            fed[id(task)].add(tag)
                            task.feed(spec, rec)
                            changed = True
                    else:
                        missing.setdefault(key, spec)
            if not changed:
                return list(missing.values())

    try:
        while True:
            missing = feed_known()
            bar.set_total(len(results) + remaining())
            wanted = {s.key(digest) for s in missing}
            for key in [k for k in inflight if k not in wanted]:
                if executor.cancel(inflight[key]):
                    del inflight[key]
                    cancelled += 1
            queue = [s for s in missing if s.key(digest) not in inflight]
            while queue and len(inflight) < executor.capacity:
                spec = queue.pop(0)
                inflight[spec.key(digest)] = executor.submit(spec, cfg_for(spec))
            if all(t.done for t in tasks) and not wanted:
                break
            if not inflight:
                raise RuntimeError(f"{name}: tasks want runs but none could be submitted")
            by_handle = {id(h): k for k, h in inflight.items()}
            done: list[Any] = []
            while not done:  # the tasks only change when a result comes in
                done = executor.wait(list(inflight.values()), poll)
            for handle in done:
                key = by_handle[id(handle)]
                del inflight[key]
                try:
                    out = executor.result(handle)
                except cf.CancelledError:
                    continue
                except Exception as exc:  # the worker itself died: record, go on
                    out = {
                        "record": {
                            "experiment": specs[key].experiment,
                            "arm": specs[key].arm,
                            "controller": specs[key].controller,
                            "index": specs[key].index,
                            "seed": specs[key].seed,
                            "fell": None,
                            "error": f"worker: {type(exc).__name__}: {exc}",
                        },
                        "trace": {},
                    }
                ran += 1
                rec = store.add(key, specs[key], out["record"], out.get("trace") or {})
                results[key] = rec
                bar.update(rec)
    finally:
        for handle in inflight.values():
            executor.cancel(handle)
        bar.close()
    errors = sum(1 for r in results.values() if r.get("error") is not None)
    return {
        "specs": specs,
        "results": results,
        "ran": ran,
        "resumed": bar.resumed,
        "cancelled": cancelled,
        "errors": errors,
        "wall_s": round(time.perf_counter() - t0, 2),
        "sim_s": round(sum(r.get("walked_s") or 0.0 for r in results.values()), 2),
        "digest": digest,
    }
