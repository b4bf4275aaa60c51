"""The plant's lockstep protocol as a state machine, without ROS (flexlink_ros.loop.lockstep)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from flexlink_ros.loop.lockstep import Effort, Lockstep, Wait

TICK = 20_000_000      # one servo period at 50 Hz, ns
TOLERANCE = 1_000_000_000


@pytest.fixture
def protocol():
    return Lockstep(timeout_s=1.0, ack_every=4, tolerance_ns=TOLERANCE, first_answer_warn_s=5.0,
                    first_resend_s=50.0)


def test_imports_no_ros():
    code = "import sys, flexlink_ros.loop.lockstep; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_only_the_awaited_tick_advances(protocol):
    # before the start nothing is awaited: any effort is stale, none is "ahead"
    assert protocol.receive(0) is Effort.STALE
    protocol.wait_for(0, now=10.0)
    assert protocol.receive(TICK) is Effort.STALE      # ahead, but the servo never answered yet
    assert protocol.receive(0) is Effort.ANSWER
    assert protocol.answer() is False                  # not a resume: it was not free-running
    protocol.wait_for(TICK, now=10.02)
    assert protocol.receive(0) is Effort.STALE         # the previous tick again (duplicate)
    assert protocol.receive(2 * TICK) is Effort.AHEAD  # after a first answer: ahead is dropped
    assert protocol.receive(TICK) is Effort.ANSWER
    assert protocol.stale == 4


def test_supervisor_waits_warns_then_runs_free_and_resumes(protocol):
    assert protocol.supervise(100.0) is Wait.NOTHING   # nothing published yet
    protocol.wait_for(0, now=0.0)
    assert protocol.supervise(4.9) is Wait.NOTHING
    assert protocol.supervise(5.0) is Wait.WARN_FIRST  # no answer to t = 0: warn ...
    assert protocol.supervise(9.9) is Wait.NOTHING     # ... again only first_answer_warn_s later
    assert protocol.supervise(10.0) is Wait.WARN_FIRST
    assert not protocol.free_run                       # never free-runs before a first answer

    protocol.receive(0)
    protocol.answer()
    protocol.wait_for(TICK, now=20.0)
    assert protocol.supervise(20.99) is Wait.NOTHING
    assert protocol.supervise(21.0) is Wait.LOST and protocol.free_run
    protocol.wait_for(2 * TICK, now=21.02)
    assert protocol.supervise(21.04) is Wait.FREE_STEP

    # free run: efforts within the tolerance before the awaited tick, or unstamped, are held
    assert protocol.receive(0) is Effort.HOLD
    assert protocol.receive(TICK) is Effort.HOLD
    assert protocol.receive(3 * TICK) is Effort.OUT_OF_WINDOW
    protocol.wait_for(2 * TOLERANCE, now=30.0)
    assert protocol.receive(TOLERANCE - 1) is Effort.OUT_OF_WINDOW
    assert protocol.receive(TOLERANCE) is Effort.HOLD
    assert protocol.stale == 0                         # held or dropped, never counted stale

    assert protocol.receive(2 * TOLERANCE) is Effort.ANSWER
    assert protocol.answer() is True                   # the awaited answer ends the free run
    assert not protocol.free_run
    protocol.wait_for(2 * TOLERANCE + TICK, now=31.0)
    assert protocol.supervise(31.5) is Wait.NOTHING


def test_timeout_can_change_while_running(protocol):
    protocol.wait_for(0, now=0.0)
    protocol.answer()
    protocol.wait_for(TICK, now=0.0)
    protocol.timeout_s = 0.3
    assert protocol.supervise(0.29) is Wait.NOTHING
    assert protocol.supervise(0.3) is Wait.LOST


def test_observers_acknowledge_every_ack_every_samples_but_not_in_free_run(protocol):
    due = [protocol.ack_due() for _ in range(12)]
    assert due == [False, False, False, True] * 3
    protocol.wait_for(0, now=0.0)
    protocol.answer()
    protocol.supervise(2.0)
    assert protocol.free_run
    assert not any(protocol.ack_due() for _ in range(12))
    protocol.answer()
    assert [protocol.ack_due() for _ in range(4)] == [False, False, False, True]


def test_stop_and_end(protocol):
    assert not protocol.reached(5 * TICK)
    protocol.wait_for(4 * TICK, now=0.0)
    assert not protocol.reached(None)
    assert not protocol.reached(5 * TICK)
    protocol.wait_for(5 * TICK, now=0.0)
    assert protocol.reached(5 * TICK)
    protocol.stop()
    assert protocol.awaiting is None
    assert protocol.supervise(100.0) is Wait.NOTHING
    assert protocol.receive(5 * TICK) is Effort.STALE


def test_an_unanswered_first_tick_is_published_again():
    """t = 0 may go out before a reader is matched: it is published again every
    first_resend_s until answered, and never once the servo has answered."""
    p = Lockstep(timeout_s=1.0, ack_every=4, tolerance_ns=TOLERANCE, first_answer_warn_s=5.0,
                 first_resend_s=2.0)
    p.wait_for(0, now=0.0)
    assert p.supervise(1.9) is Wait.NOTHING
    assert p.supervise(2.0) is Wait.RESEND
    assert p.supervise(3.9) is Wait.NOTHING            # again only first_resend_s later
    assert p.supervise(4.0) is Wait.RESEND
    assert p.supervise(5.0) is Wait.WARN_FIRST         # the warning still comes
    assert p.awaiting == 0                             # still t = 0: nothing advanced
    assert p.receive(0) is Effort.ANSWER
    p.answer()
    p.wait_for(TICK, now=10.0)
    assert p.receive(0) is Effort.STALE                # the answer to a repeat is ignored
    assert p.supervise(10.5) is Wait.NOTHING
    assert p.supervise(11.0) is Wait.LOST              # after t = 0: free run, no resend
