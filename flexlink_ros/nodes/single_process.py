"""The plant, servo and player nodes in one process on one SingleThreadedExecutor.

In lockstep the three nodes still publish every topic (recorders and other observers see the
same streams as from three processes), but the loop does not go through DDS: a steady timer
on the plant node runs ticks in batches, handing each sample to the player and the servo and
the servo's torque back to the plant as plain calls. Between batches the executor serves
parameters, services and the trajectory topic. That removes the per-tick executor and
transport overhead (about a millisecond per tick over DDS) and keeps the streams identical.

With observers expected (``wait_for_observers``, e.g. ``--record``) each batch waits until
they acknowledged it, so a recorder gets every sample however slow it is.

In real time the nodes talk over DDS as usual; they only share the executor.
"""
from __future__ import annotations

import os
import time
from typing import Callable

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from .common import NAMESPACE, await_acks, flush, shutdown_rclpy, steady_clock
from .dds import dds_profile_env
from .player import PlayerNode
from .plant import STARTUP_GRACE_S, PlantNode
from .servo import ServoNode

BATCH_S = 0.02       # wall time of one batch of lockstep ticks
POLL_PERIOD_S = 0.05


def _overrides(values: dict) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in values.items()]


class LocalLoop:
    """Runs the lockstep of in-process plant, servo and player nodes (see the module doc)."""

    def __init__(self, plant: PlantNode, servo: ServoNode, player: PlayerNode):
        self.plant, self.servo, self.player = plant, servo, player
        self.sample = None
        self.pending: dict[int, float] = {}   # commands the player sent ahead, by stamp
        self.ticks = 0
        self.loop_wall_s = 0.0
        self._ready_since: float | None = None
        self._timer = plant.create_timer(0.001, self._batch, clock=steady_clock())

    def _batch(self) -> None:
        plant, servo, player = self.plant, self.servo, self.player
        if plant.finished.done():
            return
        if self.sample is None:
            if plant.not_ready() or player.cmd_pub is None:
                self._ready_since = None
                return
            now = time.monotonic()
            if self._ready_since is None:
                self._ready_since = now
            if plant.wait_for_observers and now - self._ready_since < STARTUP_GRACE_S:
                return
            self.sample = plant.start_lockstep()
        start = time.perf_counter()
        end = start + BATCH_S
        s = self.sample
        pending = self.pending
        advance_player, answer_servo, answer_plant = player.advance_to, servo.answer, plant.answer
        clock = time.perf_counter
        while s is not None:
            stamp = s.stamp_ns
            # the player sees the clock of this tick first, as over DDS (one tick ahead)
            for tick, theta_c in advance_player(stamp):
                pending[tick] = theta_c
            tau = answer_servo(stamp, pending.pop(stamp), s.theta, s.theta_dot)
            s = answer_plant(tau)
            self.ticks += 1
            if clock() >= end:
                break
        self.sample = s
        if plant.wait_for_observers:
            # observers (recorders) are far slower than this loop: let them acknowledge each
            # batch, so no sample falls out of the writers' history before they have it
            for node in (plant, servo, player):
                await_acks(node.publishers)
        self.loop_wall_s += clock() - start


def run_graph(namespace: str = NAMESPACE, plant: dict | None = None, servo: dict | None = None,
              player: dict | None = None, poll: Callable[[], str] | None = None,
              setup: Callable[[], list] | None = None, ros_args: list[str] | None = None) -> dict:
    """Run the graph in this process until the plant finishes or ``poll()`` returns a reason.

    Parameters
    ----------
    namespace : str
        Namespace of the three nodes.
    plant, servo, player : dict
        ROS parameter values of each node (as ``-p name:=value`` would give them).
    poll : callable, optional
        Called every 50 ms of wall time; a non-empty string stops the run with that reason.
    setup : callable, optional
        Called once rclpy is initialised; returns more nodes for the same executor.
    ros_args : list of str, optional
        ROS arguments for every node (``--log-level warn``, remappings, ...).

    Returns
    -------
    dict
        ``finished`` (bool), ``failure`` (why the plant stopped early, or ''), ``reason``,
        ``ticks``, ``loop_wall_s`` (wall time inside the
        lockstep batches), ``wall_s`` (whole run), ``sim_time_s``.
    """
    os.environ.update(dds_profile_env(os.environ))
    argv = ["flexlink-bringup"] + (["--ros-args", *ros_args] if ros_args else [])
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    executor = None
    try:
        p_values = dict(plant or {})
        mode = p_values.get("mode", "lockstep")
        local = mode == "lockstep"
        nodes.append(PlantNode(local=local, namespace=namespace,
                               parameter_overrides=_overrides(p_values)))
        nodes.append(ServoNode(local=local, namespace=namespace,
                               parameter_overrides=_overrides(servo or {})))
        nodes.append(PlayerNode(local=local, namespace=namespace,
                                parameter_overrides=_overrides(player or {})))
        plant_node = nodes[0]
        loop = LocalLoop(*nodes) if local else None
        if setup is not None:
            nodes.extend(setup())
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        reason = ""

        def check() -> None:
            nonlocal reason
            if poll is not None and not reason:
                reason = poll() or ""
        plant_node.create_timer(POLL_PERIOD_S, check, clock=steady_clock())
        started = time.perf_counter()
        while not plant_node.finished.done() and not reason:
            executor.spin_once(timeout_sec=POLL_PERIOD_S)
        wall = time.perf_counter() - started
        for node in nodes:
            flush(node)
        return {"finished": plant_node.finished.done() and not plant_node.failure,
                "failure": plant_node.failure, "reason": reason,
                "ticks": loop.ticks if loop else None,
                "loop_wall_s": loop.loop_wall_s if loop else None, "wall_s": wall,
                "sim_time_s": plant_node.core.now_ns / 1e9}
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=0.5)
        shutdown_rclpy(nodes)  # if it hangs, bringup leaves once the other processes stopped
