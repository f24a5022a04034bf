"""``nao-walk view``: a browser viewer of the running graph (default) or of a bag (``--bag``).

Serves a local page (viser; http://127.0.0.1:8080/ by default) with the robot, the footsteps
planned and taken, the reference / model / measured ZMP and CoM, the support polygon, step
modifications and a fall, beside time plots of ZMP and CoM; play / pause, speed and a time
slider. Runs until Ctrl-C (or ``--duration``); prints ``nao-walk view: serving URL`` once the
page is up.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bag", type=Path, default=None, help="show this bag instead of live topics")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0 = any free)")
    p.add_argument("--speed", type=float, default=1.0, help="initial playback speed (×)")
    p.add_argument("--play", action="store_true", help="start playing the bag at once")
    p.add_argument("--start", type=float, default=None, help="start at this time [s] (bag)")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (live)")
    p.add_argument("--update-hz", type=float, default=20.0, help="scene updates per second")
    p.add_argument("--plot-window", type=float, default=8.0, help="plotted history [s]")
    p.add_argument("--duration", type=float, default=None, help="exit after this many s")


def run(args: argparse.Namespace) -> int:
    from walk_control.bag.common import BagError
    from walk_control.core.params import ParameterError
    from walk_control.core.preview_control import load_controller_params
    from walk_control.viewer.app import SourceInfo, Viewer, ViewerParams
    from walk_control.viewer.recording import Recording

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("websockets").setLevel(logging.WARNING)
    try:
        params = ViewerParams(
            host=args.host,
            port=args.port,
            speed=args.speed,
            update_hz=args.update_hz,
            plot_before_s=args.plot_window,
        )
        controller = load_controller_params()
    except ParameterError as exc:
        print(f"nao-walk view: {exc}", file=sys.stderr)
        return 2
    live = None
    if args.bag is not None:
        from walk_control.viewer.bag_source import bag_topics, load_recording

        try:
            src = load_recording(args.bag, controller.dt)
            recorded = set(bag_topics(args.bag))
        except BagError as exc:
            print(f"nao-walk view: {exc}", file=sys.stderr)
            return 1
        recording = src.recording
        info = SourceInfo(f"bag `{args.bag}`", live=False, recorded=recorded, notes=src.notes)
        print(f"loaded {args.bag} in {src.load_s:.1f} s", file=sys.stderr)
    else:
        from walk_control.viewer.live_source import LiveSource

        recording = Recording(controller.dt)
        domain = args.domain_id if args.domain_id is not None else os.environ.get("ROS_DOMAIN_ID")
        live = LiveSource(recording, args.domain_id)
        try:
            live.start()
        except RuntimeError as exc:
            print(f"nao-walk view: {exc}", file=sys.stderr)
            return 1
        info = SourceInfo(
            f"live topics (ROS_DOMAIN_ID {domain or 0})", live=True, stopped=live.stopped
        )
    try:
        viewer = Viewer(recording, info, params, com_height=controller.com_height)
    except OSError as exc:  # the port is taken, the address cannot be bound
        print(f"nao-walk view: cannot serve on {args.host}:{args.port}: {exc}", file=sys.stderr)
        if live is not None:
            live.stop()
        return 1
    if args.start is not None:
        span = recording.time_range()
        if span is not None:
            viewer.playback.set_range(*span)
            viewer.playback.seek(round(args.start * 1e9))
    if args.play and not info.live:
        viewer.playback.set_playing(True)
    print(f"nao-walk view: serving {viewer.url}", flush=True)
    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        viewer.run(stop, duration=args.duration)
    finally:
        viewer.close()
        if live is not None:
            live.stop()
    return 0
