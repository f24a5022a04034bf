"""The viewer: one viser server with the scene, the time plots and the playback controls.

viser serves its own page (three.js scene, React GUI) and pushes scene updates over a
websocket, so a browser tab can open, close or reconnect at any time without affecting the
viewer. The loop (:meth:`Viewer.run`) advances the playback clock, builds the
:class:`~walk_control.viewer.walk_state.WalkFrame` of the current time and hands it to the
scene; the plots and the status text follow at a lower rate.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from walk_control.core.params import ParameterError
from walk_control.viewer.bodies import RobotBodies
from walk_control.viewer.plots import CURSOR_LABEL, CURSOR_SCALE, PlotSeries, window
from walk_control.viewer.recording import Recording
from walk_control.viewer.scene import SceneView
from walk_control.viewer.walk_state import WalkFrame, WalkLog, frame_at

__all__ = ["Playback", "Viewer", "ViewerParams"]

log = logging.getLogger(__name__)

SPEEDS = ("0.1", "0.25", "0.5", "1", "2", "4")


@dataclass(frozen=True)
class ViewerParams:
    """How the viewer serves and draws (validated; the CLI's options)."""

    host: str = "127.0.0.1"
    port: int = 8080
    update_hz: float = 20.0  # scene updates per wall second
    plot_hz: float = 4.0  # plot and status updates per wall second
    plot_before_s: float = 8.0  # plotted history before the cursor [s]
    plot_after_s: float = 2.0  # and after it (bags) [s]
    speed: float = 1.0  # initial playback speed (× real time)
    contact_force: float = 5.0  # FSR force above which a foot supports [N]
    max_age_s: float = 1.0  # older messages are not shown as current [s]
    modification_memory_s: float = 2.0  # how long a step modification stays marked [s]

    def __post_init__(self) -> None:
        if not self.host:
            raise ParameterError("host: must not be empty")
        if not (0 <= self.port <= 65535):
            raise ParameterError(f"port: must be in 0..65535, got {self.port}")
        for name in ("update_hz", "plot_hz", "speed"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"{name}: must be finite and > 0, got {v}")
        for name in (
            "plot_before_s",
            "plot_after_s",
            "contact_force",
            "max_age_s",
            "modification_memory_s",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"{name}: must be finite and >= 0, got {v}")


class Playback:
    """The scene's time: play / pause, speed, seek; in live mode optionally following the
    newest message. Times in ns; thread-safe (GUI callbacks and the loop both use it)."""

    def __init__(self, speed: float = 1.0, live: bool = False) -> None:
        self._lock = threading.Lock()
        self.t_min = 0
        self.t_max = 0
        self.t = 0
        self.speed = float(speed)
        self.playing = False
        self.live = live
        self.follow = live

    def set_range(self, t_min: int, t_max: int) -> None:
        with self._lock:
            self.t_min, self.t_max = int(t_min), int(max(t_min, t_max))
            if self.follow:
                self.t = self.t_max
            self.t = min(max(self.t, self.t_min), self.t_max)

    def seek(self, t: int) -> None:
        """Jump to ``t`` (clamped); in live mode a jump back stops following."""
        with self._lock:
            self.t = int(min(max(t, self.t_min), self.t_max))
            if self.live:
                self.follow = self.t >= self.t_max

    def set_playing(self, playing: bool) -> None:
        with self._lock:
            if playing and self.t >= self.t_max and not self.live:
                self.t = self.t_min  # play again from the start
            self.playing = bool(playing)

    def advance(self, wall_dt: float) -> int:
        """Move on by ``wall_dt`` wall seconds × speed; stops at the end (a bag) or follows
        the newest message (live)."""
        with self._lock:
            if self.follow:
                self.t = self.t_max
            elif self.playing:
                self.t = min(self.t + round(wall_dt * self.speed * 1e9), self.t_max)
                if self.t >= self.t_max and not self.live:
                    self.playing = False
            return self.t


@dataclass
class SourceInfo:
    """What the status panel says about the source."""

    text: str  # e.g. "bag out/demo/bag" or "live (ROS_DOMAIN_ID 42)"
    live: bool
    recorded: set[str] | None = None  # topics in the bag's index (None: live)
    notes: dict[str, str] = field(default_factory=dict)
    stopped: Callable[[], str | None] | None = None  # live: why the source stopped, if so


class Viewer:
    """A viser server showing ``recording``; :meth:`step` draws once, :meth:`run` loops."""

    def __init__(
        self,
        recording: Recording,
        source: SourceInfo,
        params: ViewerParams | None = None,
        *,
        com_height: float,
        bodies: RobotBodies | None = None,
    ) -> None:
        import viser
        import viser.uplot

        self.params = params if params is not None else ViewerParams()
        self.recording = recording
        self.source = source
        self.bodies = bodies if bodies is not None else RobotBodies()
        self.log = WalkLog(recording, self.bodies)
        self.series = PlotSeries(recording)
        self.playback = Playback(self.params.speed, live=source.live)
        self._uplot = viser.uplot
        self.server = viser.ViserServer(
            host=self.params.host, port=self.params.port, verbose=False
        )
        self.server.gui.configure_theme(control_width="large", dark_mode=False)
        self.scene = SceneView(self.server, self.bodies, com_height)
        self.frame: WalkFrame | None = None
        self.frames_drawn = 0
        self._last_plot = -math.inf
        self._plots: dict[int, Any] = {}
        self._plot_labels: dict[int, tuple[str, ...]] = {}
        self._status_text = ""
        self._drawn_key: tuple[int, int, int] | None = None
        self._aimed = False  # initial camera aimed at the robot
        self._build_gui()

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        return f"http://{self.params.host}:{self.port}/"

    # -- GUI --------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        self.status = gui.add_markdown("loading …")
        with gui.add_folder("Time"):
            self.play_button = gui.add_button("Play" if not self.source.live else "Pause")
            self.speed = gui.add_dropdown(
                "Speed", SPEEDS, initial_value=_speed_label(self.params.speed)
            )
            self.time_slider = gui.add_slider(
                "Time [s]", min=0.0, max=1.0, step=0.01, initial_value=0.0
            )
            self.follow = (
                gui.add_checkbox("Follow live", initial_value=True) if self.source.live else None
            )
            self.look_button = gui.add_button("Look at the robot")
        self.plot_folder = gui.add_folder("ZMP and CoM")

        @self.play_button.on_click
        def _(_: Any) -> None:
            pb = self.playback
            if pb.follow:  # live and following: pause at the newest message
                pb.follow = False
                pb.set_playing(False)
                if self.follow is not None:
                    self.follow.value = False
            else:
                pb.set_playing(not pb.playing)
            self._sync_play_label()

        @self.look_button.on_click
        def _(_: Any) -> None:
            self.look_at_robot(all_clients=True)

        @self.speed.on_update
        def _(_: Any) -> None:
            self.playback.speed = float(self.speed.value)

        @self.time_slider.on_update
        def _(event: Any) -> None:
            if event.client is None:
                return  # the loop moved it
            self.playback.seek(round(float(self.time_slider.value) * 1e9))
            if self.follow is not None and not self.playback.follow:
                self.follow.value = False

        if self.follow is not None:

            @self.follow.on_update
            def _(event: Any) -> None:
                if event.client is None:
                    return
                self.playback.follow = bool(self.follow.value)  # type: ignore[union-attr]
                self._sync_play_label()

        self._sync_play_label()

    def look_at_robot(self, all_clients: bool = False) -> None:
        """Aim the camera at the torso's ground point from behind-left: the initial camera of
        new pages, and with ``all_clients`` every open page's."""
        f = self.frame
        if f is None or f.torso is None:
            return
        x, y = (float(v) for v in f.torso[:2, 3])
        target = (x, y, 0.15)
        eye = (x - 0.55, y - 0.85, 0.5)
        self.server.initial_camera.look_at = target
        self.server.initial_camera.position = eye
        if all_clients:
            for client in self.server.get_clients().values():
                client.camera.look_at = target
                client.camera.position = eye

    def _sync_play_label(self) -> None:
        running = self.playback.playing or self.playback.follow
        self.play_button.label = "Pause" if running else "Play"

    # -- one update -------------------------------------------------------------------------
    def step(self, wall_dt: float, *, force_plots: bool = False) -> WalkFrame | None:
        """Advance the clock by ``wall_dt`` and draw the frame of the new time."""
        span = self.recording.time_range()
        if span is None:
            self._update_status(None, force=force_plots)
            return None
        self.playback.set_range(*span)
        t = self.playback.advance(wall_dt)
        p = self.params
        key = (t, self.recording.generation, self.recording.size())
        now = time.monotonic()
        if key == self._drawn_key and not force_plots:
            if now - self._last_plot >= 1.0 / p.plot_hz:  # the status still ages (live)
                self._last_plot = now
                self._update_status(self.frame)
            return self.frame  # nothing new: the browser has this frame already
        self._drawn_key = key
        frame = frame_at(
            self.recording,
            self.log,
            self.bodies,
            t,
            max_age_s=p.max_age_s,
            contact_force=p.contact_force,
            modification_memory_s=p.modification_memory_s,
        )
        self.scene.show(frame)
        self.frame = frame
        if not self._aimed and frame.torso is not None:
            self._aimed = True
            self.look_at_robot()
        self.frames_drawn += 1
        slider = self.time_slider
        lo, hi = span[0] * 1e-9, max(span[1] * 1e-9, span[0] * 1e-9 + 0.01)
        if slider.min != lo or slider.max != hi:
            slider.min, slider.max = lo, hi
        slider.value = round(min(max(frame.t, lo), hi), 2)
        if self.playback.playing is False and not self.playback.follow:
            self._sync_play_label()
        if force_plots or now - self._last_plot >= 1.0 / p.plot_hz:
            self._last_plot = now
            self._update_plots(frame.t)
            self._update_status(frame, force=force_plots)
        return frame

    def _update_plots(self, t_s: float) -> None:
        uplot = self._uplot
        after = 0.0 if self.playback.follow else self.params.plot_after_s
        self.series.update(t_s - self.params.plot_before_s, t_s + after)
        for axis, title in ((0, "x (sagittal) [m]"), (1, "y (lateral) [m]")):
            w = window(self.series, axis, t_s, self.params.plot_before_s, after)
            if w is None:
                continue
            data = (w.t, *w.columns)
            handle = self._plots.get(axis)
            if handle is not None and self._plot_labels.get(axis) == w.labels:
                handle.data = data
                continue
            if handle is not None:
                handle.remove()
            series = (
                uplot.Series(label="t [s]"),
                *(
                    uplot.Series(label=label, stroke=colour, width=1.5)
                    if label != CURSOR_LABEL
                    else uplot.Series(label=label, stroke=colour, width=2, scale=CURSOR_SCALE)
                    for label, colour in zip(w.labels, w.colours, strict=True)
                ),
            )
            with self.plot_folder:
                self._plots[axis] = self.server.gui.add_uplot(
                    data=data,
                    series=series,
                    title=title,
                    scales={
                        "x": uplot.Scale(time=False, auto=True),
                        CURSOR_SCALE: uplot.Scale(auto=False, range=(0.0, 1.0)),
                    },
                    legend=uplot.Legend(show=True),
                    aspect=1.6,
                    order=axis,
                )
            self._plot_labels[axis] = w.labels

    def status_lines(self, f: WalkFrame | None) -> list[str]:
        """The status panel's text (also what the tests read)."""
        rec = self.recording
        src = self.source
        lines = [f"**Source:** {src.text}"]
        span = rec.time_range()
        if span is not None:
            lines.append(f"Recorded: {span[0] * 1e-9:.2f} – {span[1] * 1e-9:.2f} s")
        if src.live:
            last = rec.last_message_wall
            if last is None:
                lines.append("Waiting for the graph's topics …")
            else:
                ago = time.monotonic() - last
                if ago > 2.0:
                    lines.append(f"No message for {ago:.0f} s: the graph has stopped or paused.")
            why = src.stopped() if src.stopped is not None else None
            if why:
                lines.append(f"Live source stopped: {why}")
        if f is not None:
            lines.append(f"**t = {f.t:.2f} s**" + (f" — {f.phase}" if f.phase else ""))
            lines.append(
                f"Torso pose: {f.torso_source}" if f.torso_source else "Robot not shown (no pose)"
            )
            if f.support_source:
                lines.append(f"Support polygon from: {f.support_source}")
            mods = f"Step modifications so far: {f.modification_count}"
            if f.modifications:
                m = f.modifications[-1]
                mods += f" (last at {m.stamp * 1e-9:.2f} s: {m.side.name.lower()} foot"
                mods += f", {100 * m.shift:.1f} cm)" if math.isfinite(m.shift) else ")"
            lines.append(mods)
            if f.fall_stamp is not None:
                lines.append(f"**FALL at t = {f.fall_stamp * 1e-9:.2f} s**")
        present = set(rec.present())
        missing = [
            (name, spec.shows)
            for name, spec in rec.specs.items()
            if name not in present and name != "/sim/fall"
        ]
        if src.recorded is not None:
            absent = [(n, s) for n, s in missing if n not in src.recorded]
            empty = [(n, s) for n, s in missing if n in src.recorded]
        else:
            absent, empty = [], missing
        if absent:
            lines.append("**Not in the bag** (so not shown):")
            lines += [f"- `{n}`: {s}" for n, s in absent]
        if empty:
            lines.append("**No messages yet**:" if src.live else "**Recorded, but empty**:")
            lines += [f"- `{n}`: {s}" for n, s in empty]
        for topic, note in src.notes.items():
            lines.append(f"- `{topic}` left out: {note}")
        bad = {t: c for t, c in rec.counts().items() if c["rejected"]}
        if bad:
            lines.append("**Rejected messages:**")
            lines += [f"- `{t}`: {c['rejected']} ({rec[t].last_error})" for t, c in bad.items()]
        if rec.restarts:
            lines.append(f"Restarts of the run seen: {rec.restarts}")
        return lines

    def _update_status(self, f: WalkFrame | None, force: bool = False) -> None:
        text = "\n\n".join(self.status_lines(f))
        if text != self._status_text or force:
            self._status_text = text
            self.status.content = text

    # -- loop -------------------------------------------------------------------------------
    def run(self, stop: threading.Event, duration: float | None = None) -> None:
        """Draw at ``update_hz`` until ``stop`` is set (or ``duration`` wall seconds)."""
        period = 1.0 / self.params.update_hz
        t_start = last = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            try:
                self.step(now - last)
            except Exception:  # a bug in drawing one frame must not end the viewer
                log.exception("viewer: drawing the frame failed")
            last = now
            if duration is not None and now - t_start >= duration:
                break
            stop.wait(max(0.0, period - (time.monotonic() - now)))

    def close(self) -> None:
        self.server.stop()


def _speed_label(speed: float) -> str:
    best = min(SPEEDS, key=lambda s: abs(float(s) - speed))
    return best
