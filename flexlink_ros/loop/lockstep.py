"""The plant's side of the lockstep tick protocol, in plain Python (no ROS import).

The plant publishes the sample of tick t_k and waits for the servo's effort stamped t_k; only
that answer advances it one servo period. An effort for another tick is stale (a duplicate or a
late one) or ahead of the plant. If no answer comes for ``timeout_s`` wall seconds the plant
runs on in real time with the held torque ("free run"), taking any effort stamped within
``tolerance_ns`` before the awaited tick (or unstamped), until the servo answers the awaited
tick again. While it is in lockstep, every ``ack_every`` published samples the observers
(recorders) get to acknowledge what they have, so that no sample falls out of a writer's
history before a slow reader has it. The sample of t = 0 is published again every
``first_resend_s`` until it is answered: it may have gone out before a reader was matched
(discovery under load), and the servo answers a repeated tick again.

:class:`Lockstep` only decides; the plant node (:mod:`flexlink_ros.nodes.plant`) publishes,
steps the physics and logs what the decisions say.
"""
from __future__ import annotations

from enum import Enum


class Effort(Enum):
    """What to do with a received effort command (:meth:`Lockstep.receive`)."""
    ANSWER = "answer"          # the awaited tick's torque: apply it and advance one period
    HOLD = "hold"              # free run: apply it as the held torque, do not advance
    OUT_OF_WINDOW = "window"   # free run: stamped outside the tolerance before the tick: drop
    AHEAD = "ahead"            # stamped after the awaited tick: drop (counted stale too)
    STALE = "stale"            # a duplicate, late, or before the start: ignore


class Wait(Enum):
    """What the wall-clock supervisor should do (:meth:`Lockstep.supervise`)."""
    NOTHING = "nothing"        # not started, stopped, or the answer is not overdue
    WARN_FIRST = "warn_first"  # no answer to t = 0 yet after first_answer_warn_s: say so
    RESEND = "resend"          # no answer to t = 0 for first_resend_s: publish t = 0 again
    LOST = "lost"              # the answer is overdue: free run begins now (say so), step
    FREE_STEP = "free_step"    # free run goes on: step one period


class Lockstep:
    """State of the plant's lockstep: the awaited tick, free run, observer acknowledgements.

    Parameters
    ----------
    timeout_s : float
        Wall seconds without the awaited answer after which the plant runs on in real time.
    ack_every : int
        Published samples between waits for the observers' acknowledgements.
    tolerance_ns : int
        Free run: an effort stamped up to this many ns before the awaited tick is held.
    first_answer_warn_s : float
        Wall seconds without an answer to t = 0 between warnings.
    first_resend_s : float
        Wall seconds without an answer to t = 0 between publications of it.
    """

    def __init__(self, timeout_s: float, ack_every: int, tolerance_ns: int,
                 first_answer_warn_s: float, first_resend_s: float = 3.0):
        self.timeout_s = timeout_s
        self.ack_every = ack_every
        self.tolerance_ns = tolerance_ns
        self.first_answer_warn_s = first_answer_warn_s
        self.first_resend_s = first_resend_s
        self.sent_at = 0.0                 # wall time the awaited tick was last published, s
        self.awaiting: int | None = None   # stamp (ns) whose effort the plant waits for
        self.answered = False              # the servo has answered at least once
        self.free_run = False              # lockstep lost its servo: running in real time
        self.stale = 0                     # efforts for other ticks (duplicates, late)
        self.wait_since = 0.0              # wall time the awaited tick was published, s
        self._since_ack = 0

    def wait_for(self, stamp_ns: int, now: float) -> None:
        """The sample of ``stamp_ns`` was published at wall time ``now``: await its effort."""
        self.awaiting = stamp_ns
        self.wait_since = now
        self.sent_at = now

    def stop(self) -> None:
        """The plant finished or failed: no tick is awaited any more."""
        self.awaiting = None

    def reached(self, end_ns: int | None) -> bool:
        """The awaited tick is at or past ``end_ns`` (None: no end), so the run is done."""
        return end_ns is not None and self.awaiting is not None and self.awaiting >= end_ns

    def receive(self, stamp_ns: int) -> Effort:
        """Classify an effort stamped ``stamp_ns`` (0: unstamped)."""
        if stamp_ns == self.awaiting:
            return Effort.ANSWER
        if self.free_run and self.awaiting is not None:
            if stamp_ns and not self.awaiting - self.tolerance_ns <= stamp_ns <= self.awaiting:
                return Effort.OUT_OF_WINDOW
            return Effort.HOLD
        self.stale += 1
        if self.awaiting is not None and self.answered and stamp_ns > self.awaiting:
            return Effort.AHEAD
        return Effort.STALE

    def answer(self) -> bool:
        """The awaited tick was answered; returns True if this ends a free run."""
        self.answered = True
        resumed = self.free_run
        self.free_run = False
        return resumed

    def supervise(self, now: float) -> Wait:
        """Wall-clock check at wall time ``now`` (the plant calls it every servo period)."""
        if self.awaiting is None:
            return Wait.NOTHING
        waited = now - self.wait_since
        if not self.answered:
            if waited >= self.first_answer_warn_s:
                self.wait_since = now
                return Wait.WARN_FIRST
            if now - self.sent_at >= self.first_resend_s:
                self.sent_at = now
                return Wait.RESEND
            return Wait.NOTHING
        if self.free_run:
            return Wait.FREE_STEP
        if waited < self.timeout_s:
            return Wait.NOTHING
        self.free_run = True
        return Wait.LOST

    def ack_due(self) -> bool:
        """A sample was published; True every ``ack_every`` samples (never in free run, where
        a subscriber cut off would stall the plant)."""
        if self.free_run:
            return False
        self._since_ack += 1
        if self._since_ack >= self.ack_every:
            self._since_ack = 0
            return True
        return False
