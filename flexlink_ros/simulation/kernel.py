"""Compiled kernel of the closed loop: the same arithmetic as :mod:`.plant` and :func:`.simulate`.

:class:`~.plant.Plant` and :func:`~.closed_loop.simulate_reference` stay the readable reference;
this module repeats their hybrid RK4 step, the Illinois location of stick-slip events, the ZOH PD
servo, the sensor model and the plant effects listed in :data:`KERNEL_EFFECTS` (backlash and
the second mode on a port of the extended hybrid integrator, ``_kernel_jit.ext_*``), operation
for operation, compiled with numba (``cache=True``: compiled once per installed source, then
loaded from numba's on-disk cache). Tests check agreement with the reference to 1e-12 rad on
every event kind and every covered effect.

Adding an effect to the kernel is a local change: give its parameters slots in the coefficient
vector (:func:`pack_coefficients`), add its term where the reference has it (friction in
``acc_slide``, external torques in ``_forces`` / ``ext_external``, torque limits or delays in
``advance``, all in ``_kernel_jit``), declare those functions and slots in its effect module
(``kernel_terms``, ``kernel_slots`` in ``flexlink_ros/effects/<name>.py``: :data:`KERNEL_EFFECTS`
is built from them) and add its case to the agreement test. An effect that declares none
never runs in the kernel: :func:`covers` says no and the callers take the reference path.
"""
from __future__ import annotations

import importlib
import os
import time

import numpy as np

from .. import effects as _effects

#: Effects the kernel implements; any other effect in ``params.effects`` takes the reference.
#: Each effect module declares its kernel functions and slots (flexlink_ros/effects/*.py).
KERNEL_EFFECTS = _effects.kernel_effects()

# Slots of the coefficient vector (one row per batch member). ST_EX, ST_V: Stribeck excess
# fs - cd and velocity; DIFF: rate by backward difference of the measured angle; XT: the
# extended plant (backlash and/or second mode) with its inertias Jh (hub + link), Jr (motor
# side), Je (seen by impacts), second mode M2, K2, c2, Mtq2, half gap, and a2 = Mtq/Mqq,
# a3 = Mtq2/M2, schur = Mtq a2 + Mtq2 a3 (plant._ExtendedPlant); TIP2: the second mode's tip
# gain (effects.second_mode.tip_gain; 1 without it).
(J, MTQ, MQQ, KQQ, KC, CQ, BV, CD, S0, SPHI, GP, COG_A, COG_N, COG_PH, LAG, EXT, BRK, LIMIT,
 DELAY, H_MAX, TIP_LIMIT, PHI_L, KP, KD, RES, ST_EX, ST_V, DIFF, XT, JH, JR, JE, M2, K2, C2,
 MTQ2, GAP, A2, A3, SCHUR, TIP2, N_COEF) = range(42)

# Slots of the state vector S: hub angle, link mode, their rates, the hub's friction mode (0
# stuck, +-1 sliding), stick / slip / reversal counts, time, then (extended plant only) second
# mode and its rate, motor - hub angle, motor rate, contact (+-1, 0 in the gap, 2 locked), the
# friction mode of the motor side, contact events.
N_STATE = 16

# Kernel status codes (0: ran to the end).
OK, CHATTER, INVALID, BAD_TORQUE = 0, 1, 2, 3

_compiled = None       # the jitted functions, once loaded
_load_seconds = None   # wall time of the first load (compile or cache load)
_disabled_reason = None


def covers(params, torque_disturbance=None) -> bool:
    """True when the kernel implements everything ``params`` switch on (flexible model)."""
    if params.model.type != "flexible":
        return False
    if not set(params.effects) <= KERNEL_EFFECTS:
        return False
    for name, body in params.effects.items():  # e.g. a compliant mesh (effects/backlash.py)
        skips = _effects.EFFECTS[name].kernel_skips
        if skips is not None and skips(body) is not None:
            return False
    return available()


def available() -> bool:
    """numba is importable and the kernel is not switched off (FLEXLINK_KERNEL=0)."""
    if os.environ.get("FLEXLINK_KERNEL", "1") == "0":
        return False
    return _load() is not None


def load_seconds() -> float | None:
    """Wall time of importing numba and the kernel module in this process, s (compiling or
    loading the cache happens at each entry's first call: see benchmarks/bench_simulation.py)."""
    return _load_seconds


def pack_coefficients(plant, kp: float, kd: float, resolution: float,
                      difference: bool = False) -> np.ndarray:
    """The coefficient vector of one :class:`~.plant.Plant` (slots above), float64.

    ``difference``: the servo's rate is the backward difference of the measured angle
    (``sensor.velocity: difference``).
    """
    c = plant.coefficients
    ext = [0.0] * (N_COEF - XT)
    x = plant._ext
    h_max = plant.h_max
    if x is not None:  # the extended plant's own numbers (the same floats it computes with)
        a2, a3 = x.Mtq / x.Mqq, x.Mtq2 / x.M2
        ext = [1.0, x.Jh, x.Jr, x.Je, x.M2, x.K2, x.c2, x.Mtq2, x.gap, a2, a3,
               x.Mtq * a2 + x.Mtq2 * a3, 1.0]
        h_max = x.h_max  # bounded by its fast oscillators
    ext[TIP2 - XT] = float(getattr(plant, "tip_gain2", 1.0))
    C = np.array([c.J, c.Mtq, c.Mqq, c.Kqq, c.Kc, c.cq, c.bv, c.cd, c.S0, c.Sphi, c.gp, c.cog_a,
                  c.cog_n, c.cog_ph, 1.0 if c.lagrangian else 0.0,
                  1.0 if (c.gp != 0.0 or c.cog_a != 0.0) else 0.0, plant.breakaway,
                  plant.torque_limit, plant.delay, h_max, plant.tip_limit,
                  plant.model.integrals.phi_L, kp, kd, resolution, c.st_excess, c.st_velocity,
                  1.0 if difference else 0.0] + ext, dtype=float)
    assert C.size == N_COEF
    return C


_CACHE: dict[int, tuple[object, np.ndarray]] = {}  # id(params) -> (params, C); params are frozen


def coefficients_for(params, plant_factory, resolution: float) -> np.ndarray:
    """pack_coefficients of ``plant_factory(params)``, remembered for the last few params objects
    (callers often simulate one parameter set with many commands)."""
    hit = _CACHE.get(id(params))
    if hit is not None and hit[0] is params:
        return hit[1]
    C = pack_coefficients(plant_factory(params), params.servo.kp, params.servo.kd, resolution,
                          getattr(params.sensor, "velocity", "tachometer") == "difference")
    if len(_CACHE) >= 16:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[id(params)] = (params, C)
    return C


def run_single(C, cmd, noise, dist, theta0: float, dt: float):
    """Run the closed loop of :func:`~.closed_loop.simulate` in the kernel.

    Returns (status, rows (11, n + 1): SimResult's columns in order, counts [stick, slip,
    reversals, contact events], fail [t, th, q, w, v]).
    ``noise`` is (n + 1, 3) standard normal draws (or (0, 3): no noise), ``dist`` (n, sub) the
    torque disturbance per sub-interval (or (0, 1): none).
    """
    k = _load()
    n = cmd.size - 1
    rows = np.empty((11, n + 1))
    counts = np.zeros(4, dtype=np.int64)
    fail = np.zeros(5)
    status = k["loop"](C, cmd, noise, dist, theta0, dt, rows, counts, fail)
    return status, rows, counts, fail


#: The batch kernel steps members in pairs (False: one after the other; the same results).
BATCH_PAIRS = True


def run_batch(Cb, cmd, dt: float, pairs: bool | None = None):
    """Every member of a batch (rows of Cb) through the noise-free loop of simulate_batch.

    ``pairs``: step two members side by side (``_kernel_jit.batch_pairs``, the default
    :data:`BATCH_PAIRS`: the processor overlaps their independent RK4 chains), or one after
    the other (``_kernel_jit.batch``); the results are identical.

    Returns (out (6, B, n + 1): theta, theta_dot, q, q_dot, tip, tau; events (B,), status (B,),
    fail_tick (B,)): fail_tick is the tick after which a member left the validity range.
    """
    k = _load()
    B, n1 = cmd.shape
    out = np.empty((6, B, n1))
    events = np.zeros(B, dtype=np.int64)
    status = np.zeros(B, dtype=np.int64)
    fail_tick = np.full(B, n1, dtype=np.int64)
    if pairs is None:
        pairs = BATCH_PAIRS
    k["batch_pairs" if pairs else "batch"](Cb, cmd, dt, out, events, status, fail_tick)
    return out, events, status, fail_tick


def _load():
    """Import numba and compile (or load from the cache) the kernel; None without numba."""
    global _compiled, _load_seconds, _disabled_reason
    if _compiled is not None or _disabled_reason is not None:
        return _compiled
    start = time.perf_counter()
    try:  # heavy: imported only when a simulation needs it
        importlib.import_module("numba")
    except ImportError as exc:  # the reference path still works
        _disabled_reason = f"numba is not installed ({exc})"
        return None
    _compiled = _build()  # each entry compiles (or loads its cache) at its first call
    _load_seconds = time.perf_counter() - start
    return _compiled


def _build():
    from . import _kernel_jit as kj  # compiles, or loads numba's on-disk cache

    return {"loop": kj.loop, "batch": kj.batch, "batch_pairs": kj.batch_pairs}
