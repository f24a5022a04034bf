"""The lockstep driver (``walk_control.driver``) of the demo, bench, walk replays and player:
commands go out up to graph time + lead, once per new tick; a stopped clock is an error."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import pytest

from walk_control.driver import (
    CMD_LEAD_TICKS,
    DT_NS,
    CommandFeed,
    GraphStalledError,
    LockstepDriver,
    drive,
    profile_commands,
    unmatched,
)
from walk_control.tools.walk_report import Segment

LEAD = CMD_LEAD_TICKS * DT_NS


def _clock(ns: int) -> SimpleNamespace:
    return SimpleNamespace(clock=SimpleNamespace(sec=ns // 1_000_000_000, nanosec=ns % 10**9))


def test_feed_sends_up_to_time_plus_lead() -> None:
    """Everything stamped ≤ t + lead, each item once, in order; an endless stream is fine."""
    sent: list[int] = []
    feed = CommandFeed(((k * DT_NS, k) for k in itertools.count()), lambda s, _: sent.append(s))
    assert feed.send_until(0) == CMD_LEAD_TICKS + 1  # ticks 0..5
    assert sent[-1] == LEAD
    assert feed.send_until(0) == 0  # a re-published tick sends nothing
    assert feed.send_until(3 * DT_NS) == 3 and sent[-1] == 3 * DT_NS + LEAD
    assert sent == [k * DT_NS for k in range(len(sent))] and feed.sent == len(sent)


def test_feed_starting_at_the_first_tick_and_running_out() -> None:
    """``start_at_first_tick`` drops what is older than the first tick; a finite feed ends."""
    sent: list[int] = []
    items = [(k * DT_NS, k) for k in range(20)]
    feed = CommandFeed(items, lambda s, _: sent.append(s), start_at_first_tick=True)
    feed.send_until(7 * DT_NS)
    assert sent == [k * DT_NS for k in range(7, 13)]
    feed.send_until(100 * DT_NS)
    assert sent[-1] == 19 * DT_NS and feed.exhausted
    late = CommandFeed(items, lambda s, _: None)  # without: the backlog goes out at once
    assert late.send_until(7 * DT_NS) == 13


def test_driver_acts_once_per_new_tick() -> None:
    """A re-published ``/clock`` is no news: feed and hook run once per new tick."""
    subs: list = []
    node = SimpleNamespace(create_subscription=lambda *a: subs.append(a) or a)
    sent: list[int] = []
    ticks: list[int] = []
    feed = CommandFeed(((k * DT_NS, k) for k in itertools.count()), lambda s, _: sent.append(s))
    driver = LockstepDriver(node, feed, on_tick=ticks.append)
    (_, topic, on_clock, _) = subs[0]
    assert topic == "/clock" and driver.now_ns == -1
    for ns in (0, 0, DT_NS, DT_NS, 2 * DT_NS):
        on_clock(_clock(ns))
    assert ticks == [0, DT_NS, 2 * DT_NS] and driver.now_ns == 2 * DT_NS
    assert sent == [k * DT_NS for k in range(CMD_LEAD_TICKS + 3)]


@pytest.mark.parametrize("seen", [[], [0], [0, DT_NS]])
def test_held_driver_sends_nothing_until_released(seen: list[int]) -> None:
    """A held driver follows the clock without commanding; released, it sends from tick 0
    when no tick came (the graph waits there), else what is due at the newest tick."""
    subs: list = []
    node = SimpleNamespace(create_subscription=lambda *a: subs.append(a) or a)
    sent: list[int] = []
    ticks: list[int] = []
    feed = CommandFeed(((k * DT_NS, k) for k in itertools.count()), lambda s, _: sent.append(s))
    driver = LockstepDriver(node, feed, on_tick=ticks.append, hold=True)
    on_clock = subs[0][2]
    for ns in seen:
        on_clock(_clock(ns))
    assert sent == [] and ticks == [] and driver.now_ns == (seen[-1] if seen else -1)
    driver.release()
    last = seen[-1] if seen else 0
    assert sent == [k * DT_NS for k in range(last // DT_NS + CMD_LEAD_TICKS + 1)]
    assert ticks == seen[-1:]
    driver.release()  # once
    on_clock(_clock(last + DT_NS))
    assert sent[-1] == last + DT_NS + LEAD and ticks[-1] == last + DT_NS


def test_unmatched_names_the_endpoints_without_a_peer() -> None:
    pub = SimpleNamespace(topic_name="/cmd_vel", get_subscription_count=lambda: 0)
    sub = SimpleNamespace(topic_name="/clock", get_publisher_count=lambda: 1)
    lone = SimpleNamespace(topic_name="/walk/footsteps", get_publisher_count=lambda: 0)
    assert unmatched([pub], [sub, lone]) == ["/cmd_vel", "/walk/footsteps"]
    pub.get_subscription_count = lambda: 2
    lone.get_publisher_count = lambda: 1
    assert unmatched([pub], [sub, lone]) == []


def test_profile_commands_stamp_and_value() -> None:
    """One TwistStamped per tick from 0 with the profile's command at its stamp: through the
    profile's end plus the lead, or without end (the last command)."""
    segs = [Segment("stand", 0.05, (0.0, 0.0, 0.0)), Segment("walk", 0.05, (0.1, 0.02, 0.3))]
    cmds = list(profile_commands(segs))
    assert [s for s, _ in cmds] == [k * DT_NS for k in range(10 + CMD_LEAD_TICKS + 1)]
    for s, tw in cmds:
        assert tw.header.stamp.sec * 10**9 + tw.header.stamp.nanosec == s
    assert (cmds[4][1].twist.linear.x, cmds[5][1].twist.linear.x) == (0.0, 0.1)
    last = cmds[-1][1].twist
    assert (last.linear.x, last.linear.y, last.angular.z) == (0.1, 0.02, 0.3)
    endless = profile_commands(segs, endless=True)
    far = next(itertools.islice(endless, 500, None))
    assert far[0] == 500 * DT_NS and far[1].twist.angular.z == 0.3


def test_drive_until_done_and_stall() -> None:
    """``drive`` spins until done; a clock that stays put past the timeout raises, naming the
    sim time and where to look."""
    t = {"ns": -1, "spins": 0}

    def spin() -> None:
        t["spins"] += 1
        t["ns"] += DT_NS

    drive(spin, lambda: t["ns"], lambda: t["ns"] >= 5 * DT_NS, stall_timeout=10.0)
    assert t["spins"] == 6  # -1 + 6 ticks >= 5 ticks
    with pytest.raises(GraphStalledError, match=r"stalled at sim time 0\.05 s .*\(logs here\)"):
        drive(
            lambda: None, lambda: 5 * DT_NS, lambda: False, stall_timeout=0.05, where="logs here"
        )
