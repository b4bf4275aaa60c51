"""The hardware-grade testbed plant: an independent, more physical stand-in for the lost hardware.

ROS-free. Selected by ``model.type: hardware`` and configured by the ``hardware:`` section of the
parameter file (schema in flexlink_ros.params.HARDWARE_SCHEMA). Modules: modes (the link's
flexible modes), fem (a beam finite-element model, an independent check), gear (compliant mesh
with backlash), friction (Stribeck), amplifier, encoder, plant (the hybrid integrator).

Entry points: :func:`make_plant` and :func:`make_sensor` (the plant and the sensors for any
parameter set, used by the offline loop and the plant node) and :func:`record` (a closed-loop
recording of the hardware plant under the 50 Hz PD servo).
"""
from __future__ import annotations

from ..params import Params, dump_params
from .encoder import HardwareSensor
from .modes import ModalBeam, clamped_free_roots, modal_beam
from .plant import HardwarePlant, HardwareState


def make_plant(params: Params, theta: float = 0.0):
    """The plant for ``params``: HardwarePlant for model.type hardware, else today's Plant."""
    if params.model.type == "hardware":
        return HardwarePlant(params, theta=theta)
    from ..simulation.plant import Plant
    return Plant(params, theta=theta)


def make_sensor(params: Params, plant=None):
    """The sensor model that goes with ``make_plant(params)`` (``plant``: that plant)."""
    if params.model.type == "hardware":
        return HardwareSensor(params, plant)
    from ..simulation.closed_loop import Sensor
    return Sensor(params)


def record(params: Params, theta_c, duration: float | None = None, seed: int | None = None,
           name: str = "hardware", theta0: float = 0.0):
    """A closed-loop recording of the hardware plant (50 Hz ZOH PD on the measured signals).

    Parameters
    ----------
    params : Params
        Any parameter set; model.type is switched to hardware (the hardware section's
        defaults apply where it has none).
    theta_c : array_like
        Command, rad, one sample per servo tick (the last is held until ``duration``).
    duration : float, optional
        s; default the command's length.
    seed : int, optional
        Overrides sensor.seed (the noise of encoder, tachometer and tip sensor).

    Returns
    -------
    flexlink_ros.recording.Recording
        Measured theta, theta_dot, tip and the servo's torque command tau, on the tick grid;
        ``meta['true']`` holds the true hub angle, hub rate, tip and motor torque, and
        ``meta['events']`` the event counts.
    """
    from ..recording import Recording
    from ..simulation import simulate
    updates = {}
    if params.model.type != "hardware":
        updates["model.type"] = "hardware"
    if seed is not None:
        updates["sensor.seed"] = int(seed)
    if updates:
        params = params.replace(updates)
    res = simulate(params, theta_c, duration, theta0=theta0)
    rec = Recording.from_sim(res, name=name, params_yaml=dump_params(params),
                             rate=params.servo.rate)
    rec.meta.update({"plant": "hardware",
                     "true": {"theta": res.theta, "theta_dot": res.theta_dot, "tip": res.tip},
                     "events": {"stick": res.stick_events, "slip": res.slip_events,
                                "reversals": res.reversals}})
    return rec


__all__ = ["HardwarePlant", "HardwareSensor", "HardwareState", "ModalBeam", "clamped_free_roots",
           "make_plant", "make_sensor", "modal_beam", "record"]
