"""``nao-walk view``: what the scene shows, from a recorded lockstep walk, and the page itself
in headless Chromium, for a bag and for the live graph.

One module fixture runs a live viewer beside a short lockstep walk (``record_walk``: stand
0.5 s, walk 3.5 s at 0.1 m/s: five steps) and keeps the walk's bag; the data tests, the bag
page and the live page all use that run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from browser_helpers import Browser, missing_browser

from walk_control.bag.writer import BagWriter
from walk_control.core.gait import Side
from walk_control.viewer.app import Playback
from walk_control.viewer.bag_source import load_recording
from walk_control.viewer.bodies import RobotBodies
from walk_control.viewer.plots import CURSOR_LABEL, PlotSeries, window
from walk_control.viewer.recording import Recording
from walk_control.viewer.walk_state import WalkLog, frame_at

BASE = int(os.environ["ROS_DOMAIN_ID"])  # conftest: the run's own domain
DOMAIN = (BASE + 13) % 230 + 1
DT = 0.01
NAO_WALK = [sys.executable, "-m", "walk_control.cli"]
ROBOT_NODE = "/robot/torso_box"
SHIN = "/robot/LTibia_cylinder"


class ViewerProcess:
    """``nao-walk view`` as a child process; its output is collected by a thread."""

    def __init__(self, args: list[str], env: dict[str, str] | None = None) -> None:
        self.proc = subprocess.Popen(
            [*NAO_WALK, "view", "--port", "0", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, **(env or {})},
        )
        self.lines: list[str] = []
        self.url: str | None = None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            if line.startswith("nao-walk view: serving "):
                self.url = line.split("serving ", 1)[1].strip()

    def wait_url(self, timeout: float) -> str:
        t0 = time.monotonic()
        while self.url is None and time.monotonic() - t0 < timeout:
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        if self.url is None:
            raise AssertionError("viewer did not start:\n" + "\n".join(self.lines[-30:]))
        return self.url

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._reader.join(5)
        return int(self.proc.returncode)


@dataclass
class LiveRun:
    viewer: ViewerProcess
    bag: Path
    out: Path
    ticks: int


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory):
    from walk_control.bag.replay import record_walk
    from walk_control.tools.walk_report import Segment

    out = tmp_path_factory.mktemp("viewer")
    viewer = ViewerProcess(["--domain-id", str(DOMAIN)])
    viewer.wait_url(120)
    t0 = time.monotonic()
    res = record_walk(
        [Segment("stand", 0.5, (0.0, 0.0, 0.0)), Segment("walk", 3.5, (0.1, 0.0, 0.0))],
        out / "bag",
        mode="composed",
        seed=0,
        domain_id=DOMAIN,
        progress=False,
        listeners=1,  # tick 0 once the viewer is matched: it sees the run from its start
    )
    print(
        f"lockstep walk with the live viewer: {res.ticks} ticks in {time.monotonic() - t0:.1f} s"
    )
    yield LiveRun(viewer, out / "bag", out, res.ticks)
    code = viewer.stop()
    print("\n".join(viewer.lines[-15:]))
    assert code == 0, "the viewer did not end cleanly on SIGINT"


@pytest.fixture(scope="module")
def walk(live_run: LiveRun):
    src = load_recording(live_run.bag, DT)
    bodies = RobotBodies()
    return src, bodies, WalkLog(src.recording, bodies)


# -- what the scene shows (no browser) -----------------------------------------------------


def test_bodies_are_the_simulators_primitives_on_pinocchio_fk():
    """Every visual of the simulator's URDF is a shape; soles and links follow FK exactly."""
    import xml.etree.ElementTree as ET

    from sim_bridge.model import primitive_urdf_text
    from walk_control.core.robot_model import BODY_JOINTS
    from walk_control.core.walking_pose import initial_walking_pose

    bodies = RobotBodies()
    visuals = ET.fromstring(primitive_urdf_text()).findall("link/visual")
    assert len(bodies.shapes) == len(visuals) == 14
    q0 = initial_walking_pose(0.26)
    q = np.array([q0[n] for n in BODY_JOINTS])
    torso = np.eye(4)
    torso[:3, 3] = (0.3, -0.1, 0.31)
    shapes, soles = bodies.poses(q, torso)
    for side, name in ((Side.LEFT, "left"), (Side.RIGHT, "right")):
        expect = torso @ bodies.kin.sole_pose_in_torso(q, name)
        np.testing.assert_allclose(soles[side], expect, atol=1e-12)
    i = [s.link for s in bodies.shapes].index("torso")
    np.testing.assert_allclose(shapes[i], torso @ bodies.shapes[i].origin, atol=1e-12)


def test_frame_of_the_walk_bag(walk):
    """Mid-walk: robot on the true torso pose, footsteps planned and taken, the reference
    window of N+1 samples; the feet land within 2 cm of their plan; the measured ZMP (the
    FSR CoP) lies in the support polygon at every sampled tick."""
    src, bodies, log = walk
    rec = src.recording
    assert src.notes == {} and rec.missing() == ["/sim/fall"]  # a walk without a fall
    f = frame_at(rec, log, bodies, round(3.8e9))
    assert f.torso_source == "ground truth" and f.shapes is not None and len(f.shapes) == 14
    assert f.planned and all(s.k > 380 for s in f.planned)
    assert f.zmp_ref is not None and f.zmp_ref.shape == (101, 2)
    moved = [s for s in f.landed if s.planned.k > 60]  # touchdowns after the start
    assert len(moved) >= 4, f.landed
    for s in moved:
        assert s.actual is not None
        err = np.hypot(s.actual[0] - s.planned.x, s.actual[1] - s.planned.y)
        assert err < 0.02, (s, err)
    inside = 0
    for k in range(60, 395, 7):
        fk = frame_at(rec, log, bodies, k * 10_000_000)
        if fk.zmp_measured is None or fk.support is None or fk.support_source != "FSR":
            continue
        from matplotlib.path import Path as Polygon

        assert Polygon(fk.support).contains_point(fk.zmp_measured, radius=2e-3), k
        inside += 1
    assert inside >= 35


def test_missing_topics_are_said_and_the_rest_is_drawn(walk, tmp_path: Path):
    """A bag with only the joints, /odom and the controller state: the robot stands on the
    /odom estimate, ZMP and CoM are drawn, footsteps and the reference are not, and the
    status lists every absent topic with what it would have shown."""
    from walk_control.bag.reader import load_bag
    from walk_control.viewer.app import SourceInfo, Viewer, ViewerParams

    src, bodies, _ = walk
    keep = ["/joint_states", "/odom", "/walk/controller_state"]
    full = load_bag(src.path, keep)
    cut = tmp_path / "cut"
    with BagWriter(cut) as w:
        for name in keep:
            w.add_topic(name, full.topics[name].msgtype)
        for m in full.messages:
            w.write(m.topic, m.timestamp, m.data)
    part = load_recording(cut, DT)
    rec = part.recording
    f = frame_at(rec, WalkLog(rec, bodies), bodies, round(2.0e9))
    assert f.torso_source == "/odom" and f.shapes is not None
    assert f.zmp_model is not None and f.com_model is not None
    assert f.zmp_ref is None and not f.planned and not f.landed and f.support is None
    viewer = Viewer(
        rec,
        SourceInfo("bag", live=False, recorded=set(keep)),
        ViewerParams(port=0),
        com_height=0.26,
        bodies=bodies,
    )
    try:
        viewer.step(0.0, force_plots=True)
        text = "\n".join(viewer.status_lines(viewer.frame))
    finally:
        viewer.close()
    assert "Not in the bag" in text
    for topic in ("/walk/footsteps", "/walk/zmp_reference", "/sim/ground_truth/odom"):
        assert f"`{topic}`" in text
    assert "`/joint_states`" not in text and "Torso pose: /odom" in text


def test_bad_messages_are_counted_not_fatal(walk):
    """Corrupt bytes on three topics: each message is rejected once and counted, the frame
    falls back to the newest good message, nothing raises."""
    src, bodies, _ = walk
    rec = Recording(DT)
    good = src.recording
    for topic in ("/joint_states", "/sim/ground_truth/odom", "/walk/footsteps"):
        ch = good[topic]
        for data in ch.raw[:150]:
            rec.add(topic, data)
        rec.add(topic, data[:4] + b"\xff" * 12, stamp=ch.stamps[150])  # corrupt
    rec.add("/walk/footsteps", b"\x00\x01", stamp=ch.stamps[151])  # too short to decode
    t = ch.stamps[151]
    f = frame_at(rec, WalkLog(rec, bodies), bodies, t)
    counts = rec.counts()
    assert counts["/joint_states"]["rejected"] == 1
    assert counts["/sim/ground_truth/odom"]["rejected"] == 1
    assert counts["/walk/footsteps"]["rejected"] == 2
    assert f.shapes is not None and f.planned  # drawn from the last good messages
    assert rec.add("/joint_states", good["/joint_states"].raw[10]) is True  # older: restart
    assert rec.restarts == 1 and len(rec["/walk/footsteps"]) == 0


def test_step_modification_and_fall_are_marked(walk):
    """A step modification moving a planned touchdown by 3 cm shows from where to where;
    a /sim/fall message marks the fall from its stamp on."""
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Header

    from walk_control.nodes.wire.step_modification import modifications_to_path

    src, bodies, _ = walk
    rec = Recording(DT)
    for name, ch in src.recording.channels.items():
        for stamp, data in zip(ch.stamps, ch.raw, strict=True):
            rec.add(name, data, stamp=stamp)
    k = 150
    f = frame_at(rec, WalkLog(rec, bodies), bodies, k * 10_000_000)
    step = f.planned[0]
    new = (step.x + 0.03, step.y)
    stamp = Time(sec=1, nanosec=500_000_000)
    path = modifications_to_path([(step.side, step.k, new)], DT, stamp)
    ch = rec["/walk/step_modification"]
    i = ch.index_at(k * 10_000_000)
    ch.raw[i] = serialize_message(path)  # tick k decided this modification
    ch._cache.pop(i, None)
    fall = Header(stamp=Time(sec=2, nanosec=0), frame_id="fallen")
    rec.add("/sim/fall", serialize_message(fall))
    log = WalkLog(rec, bodies)
    f = frame_at(rec, log, bodies, (k + 5) * 10_000_000)
    assert f.modification_count == 1 and len(f.modifications) == 1
    m = f.modifications[0]
    assert (m.side, m.k_touchdown) == (step.side, step.k)
    assert m.old_xy == pytest.approx((step.x, step.y)) and m.shift == pytest.approx(0.03)
    assert f.fall_stamp == 2_000_000_000 and not f.fallen
    assert frame_at(rec, log, bodies, 2_100_000_000).fallen


def test_playback_clock():
    """Play at a speed, stop at the end, play again from the start; seek clamps; live follows
    the newest message until a seek back."""
    p = Playback(speed=2.0)
    p.set_range(0, 3_000_000_000)
    p.set_playing(True)
    assert p.advance(0.5) == 1_000_000_000
    assert p.advance(5.0) == 3_000_000_000 and not p.playing
    p.set_playing(True)
    assert p.t == 0 and p.advance(0.25) == 500_000_000
    p.seek(-5)
    assert p.t == 0
    live = Playback(live=True)
    live.set_range(0, 1_000_000_000)
    assert live.advance(0.1) == 1_000_000_000
    live.seek(200_000_000)
    live.set_range(0, 2_000_000_000)
    assert not live.follow and live.advance(0.1) == 200_000_000


def test_plot_window_and_cursor(walk):
    """The plotted window is the recorded values; the cursor is a vertical line at t."""
    src, _, _ = walk
    series = PlotSeries(src.recording)
    series.update(0.5, 2.5)
    w = window(series, 0, 1.5, 1.0, 0.5)
    assert w is not None and w.labels[-1] == CURSOR_LABEL
    cursor = w.columns[-1]
    at = np.flatnonzero(cursor >= 0)
    assert list(cursor[at]) == [0.0, 1.0] and np.all(w.t[at[0] - 1 : at[-1] + 2] == 1.5)
    cs = src.recording["/walk/controller_state"].exact(1_200_000_000)
    i = int(np.flatnonzero(np.isclose(w.t, 1.2))[0])
    assert w.columns[w.labels.index("model ZMP p̂")][i] == cs["zmp_x"]


# -- in the browser ---------------------------------------------------------------------------

needs_browser = pytest.mark.skipif(missing_browser() is not None, reason=str(missing_browser()))


def _wait_scene(b: Browser, timeout: float = 120) -> dict:
    b.wait_for(
        "const s = window.__viserSceneTree && window.__viserSceneTree.getState();"
        f" return !!(s && s['{ROBOT_NODE}'] && s['/zmp/reference']);",
        timeout,
        "the robot and the ZMP reference",
    )
    return b.scene_nodes()


def _check_scene(nodes: dict) -> None:
    robot = [n for n in nodes if n.startswith("/robot/")]
    assert len(robot) == 14, robot
    assert nodes["/footsteps/taken"]["n_points"] > 0
    assert nodes["/zmp/reference"]["n_points"] > 0
    for name in ("/zmp/model", "/zmp/measured", "/com/model", "/support/polygon"):
        assert name in nodes, name


def _slider_moves_robot(b: Browser, key: str) -> float:
    """Send ``key`` to the time slider; the shin's rendered pose must change. Returns the
    move [m]."""
    from selenium.webdriver.common.keys import Keys

    def where(thumb: object) -> str:  # the slider's state, for the failure message
        return ", ".join(
            f"{a} {thumb.get_attribute(a)}"  # type: ignore[attr-defined]
            for a in ("aria-valuemin", "aria-valuenow", "aria-valuemax")
        )

    before = b.world_matrix(SHIN)
    assert before is not None
    thumb = b.slider("Time [s]")
    at_first = where(thumb)
    b.press(thumb, getattr(Keys, key))
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60:
        after = b.world_matrix(SHIN)
        # three.js matrices are column-major: the translation is elements 12..14
        move = float(np.linalg.norm(np.subtract(after[12:15], before[12:15])))
        if move > 0.01:
            return move
        time.sleep(0.5)
    text = b.js("return document.body.innerText;")
    raise AssertionError(
        f"the robot did not move after {key} on the time slider (slider before: {at_first}; "
        f"after: {where(b.slider('Time [s]'))}); the page says:\n{text}"
    )


@pytest.fixture(scope="module")
def browser():
    b = Browser()
    yield b
    b.quit()


@needs_browser
def test_browser_bag(live_run: LiveRun, browser: Browser):
    """The page of a bag holds the robot, footsteps and ZMP; the slider moves the robot; a
    closed page does not end the viewer (the page loads again)."""
    b = browser
    viewer = ViewerProcess(["--bag", str(live_run.bag), "--start", "1.0"])
    try:
        t0 = time.monotonic()
        url = viewer.wait_url(120)
        print(f"bag viewer serving after {time.monotonic() - t0:.1f} s")
        t0 = time.monotonic()
        b.open(url)
        nodes = _wait_scene(b)
        print(f"bag page: scene in {time.monotonic() - t0:.1f} s")
        _check_scene(nodes)
        t0 = time.monotonic()
        move = _slider_moves_robot(b, "END")
        print(f"slider to the end moved the shin by {move:.3f} m in {time.monotonic() - t0:.1f} s")
        b.dismiss_notifications()
        print(f"screenshot {b.screenshot(live_run.out / 'viewer_bag.png')}")
        b.open("about:blank")  # the page is gone: its websocket closes
        time.sleep(1.0)
        assert viewer.alive()
        t0 = time.monotonic()
        b.open(url)
        _check_scene(_wait_scene(b))
        print(f"page loaded again in {time.monotonic() - t0:.1f} s")
        assert viewer.alive()
    finally:
        b.open("about:blank")
        assert viewer.stop() == 0


@needs_browser
def test_browser_live(live_run: LiveRun, browser: Browser):
    """The live viewer beside the lockstep walk: after the graph stopped it still shows the
    run (robot, footsteps, ZMP), says the graph stopped, and the slider moves the robot."""
    b = browser
    viewer = live_run.viewer
    assert viewer.alive()
    try:
        t0 = time.monotonic()
        b.open(viewer.wait_url(10))
        _check_scene(_wait_scene(b))
        print(f"live page: scene in {time.monotonic() - t0:.1f} s")
        text = b.wait_for(
            "return document.body.innerText.includes('the graph has stopped')"
            " ? document.body.innerText : null;",
            60,
            "the stopped-graph note",
        )
        assert "Torso pose: ground truth" in text
        assert "Recorded: 0.00 – " in text, text  # the whole run (it waited for the viewer)
        move = _slider_moves_robot(b, "HOME")
        print(f"slider to the start moved the shin by {move:.3f} m")
        b.dismiss_notifications()
        print(f"screenshot {b.screenshot(live_run.out / 'viewer_live.png')}")
    finally:
        b.open("about:blank")
    assert viewer.alive()
