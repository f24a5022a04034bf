"""The running graph's topics into a :class:`~walk_control.viewer.recording.Recording`.

One rclpy node (``walk_viewer``, own context, one ``SingleThreadedExecutor`` in a thread)
subscribes to every viewer topic with ``raw=True``: a callback only stores the CDR bytes, so
keeping up with ~1 000 messages/s costs little; decoding happens when the viewer draws. The
viewer only listens (it publishes nothing, so it never gates a lockstep graph). A graph that
stops simply stops the messages; one that restarts (stamps going back) restarts the recording.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from walk_control.viewer.recording import Recording
from walk_control.viewer.topics import TopicSpec

__all__ = ["LiveSource"]

log = logging.getLogger(__name__)

QUEUE_DEPTH = 100  # messages per topic the middleware may hold while the viewer draws


class LiveSource:
    """Subscribe in a background thread; :meth:`stop` ends it."""

    def __init__(self, recording: Recording, domain_id: int | None = None) -> None:
        self.recording = recording
        self.domain_id = domain_id
        self.error: str | None = None
        self.received = 0
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="walk_viewer_ros", daemon=True)

    def start(self, timeout: float = 30.0) -> None:
        """Start the node; raise ``RuntimeError`` if rclpy could not start it."""
        self._thread.start()
        if not self._ready.wait(timeout):
            raise RuntimeError(f"live source: the ROS node did not start within {timeout} s")
        if self.error:
            raise RuntimeError(f"live source: {self.error}")

    def stopped(self) -> str | None:
        """Why the source stopped (``None`` while it runs)."""
        if self.error:
            return self.error
        return None if self._thread.is_alive() or not self._ready.is_set() else "node ended"

    def _callback(self, spec: TopicSpec) -> Any:
        rec = self.recording

        def on_message(data: bytes) -> None:
            self.received += 1
            rec.add(spec.name, data)

        return on_message

    def _run(self) -> None:
        try:
            import rclpy
            from rclpy.context import Context
            from rclpy.executors import SingleThreadedExecutor
            from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

            from walk_control.viewer.topics import message_class

            context = Context()
            kwargs = {} if self.domain_id is None else {"domain_id": int(self.domain_id)}
            rclpy.init(
                args=[],
                context=context,
                signal_handler_options=rclpy.signals.SignalHandlerOptions.NO,
                **kwargs,
            )
            node = rclpy.create_node("walk_viewer", context=context)
            for spec in self.recording.specs.values():
                qos = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
                if spec.latched:
                    qos = QoSProfile(
                        depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL,
                    )
                node.create_subscription(
                    message_class(spec.msgtype), spec.name, self._callback(spec), qos, raw=True
                )
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            log.error("live source could not start: %s", self.error)
            self._ready.set()
            return
        self._ready.set()
        try:
            while not self._stop.is_set() and context.ok():
                executor.spin_once(timeout_sec=0.1)
        except Exception as exc:  # the context shut down under us, or a middleware error
            if not self._stop.is_set():
                self.error = f"{type(exc).__name__}: {exc}"
                log.error("live source ended: %s", self.error)
        finally:
            executor.remove_node(node)
            node.destroy_node()
            executor.shutdown(timeout_sec=1.0)
            context.try_shutdown()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
