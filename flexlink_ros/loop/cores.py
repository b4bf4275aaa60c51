"""What the plant, servo and player nodes do, in plain Python (no ROS import).

The ROS nodes (:mod:`flexlink_ros.nodes`) are thin adapters: they turn messages into calls on
these cores and the cores' results into messages. Everything here is deterministic and
testable without rclpy, and :func:`reference_run` plays the same cores in a plain loop, so it
reproduces a lockstep run of the ROS graph bit for bit (including a sensor faster than the
servo).

Time is counted in integer nanoseconds on the wire (message stamps) so that "the sample of
tick k" is an exact comparison; the physics keeps the float periods of the parameter file
(``params.servo.period``) so that it matches :func:`flexlink_ros.simulation.simulate` exactly.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..contract import MAX_COMMAND_ANGLE, MAX_COMMAND_RATE, check_command
from ..errors import ParameterError, SimulationError
from ..params import Params
from ..hardware import make_plant, make_sensor
from ..simulation import pd_torque
from ..simulation.closed_loop import command_samples

NS_PER_S = 1_000_000_000
MAX_TRAJECTORY_S = 24 * 3600.0  # longest trajectory a player takes, s


class BadMessage(ValueError):
    """A received message that must be dropped; the text says why."""


def period_ns(rate: float, what: str = "rate") -> int:
    """The period of ``rate`` (Hz) in whole nanoseconds.

    Raises
    ------
    ParameterError
        If the rate is not a positive finite number.
    """
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise ParameterError("must be a positive number of Hz", field=what, value=rate)
    return int(round(NS_PER_S / rate))


def stamp_ns(sec: int, nanosec: int) -> int:
    """Nanoseconds of a builtin_interfaces/Time (sec, nanosec); negative stamps are rejected."""
    if sec < 0 or not 0 <= nanosec < NS_PER_S:
        raise BadMessage(f"invalid stamp sec={sec} nanosec={nanosec}")
    return sec * NS_PER_S + nanosec


# --------------------------------------------------------------------------------------------
# message checks
# --------------------------------------------------------------------------------------------

def joint_values(names: Sequence[str], fields: dict[str, Sequence[float]], joint: str,
                 required: Sequence[str], optional: Sequence[str] = ()) -> dict[str, float]:
    """The values of one joint from JointState-like arrays, or :class:`BadMessage`.

    Parameters
    ----------
    names : sequence of str
        ``msg.name``. Must hold ``joint`` once and no duplicates.
    fields : dict
        Field name -> array (``msg.position``, ``msg.velocity``, ``msg.effort``).
    joint : str
        The joint whose values are wanted, e.g. ``"hub"``.
    required : sequence of str
        Fields that must have one finite value per name.
    optional : sequence of str
        Fields that may be empty; if not empty they must have one value per name and the
        joint's value must be finite. A missing optional value is returned as 0.0.

    Returns
    -------
    dict
        Field name -> the joint's value.
    """
    names = list(names)
    if joint not in names:
        raise BadMessage(f"joint names {names} do not include '{joint}'")
    if len(set(names)) != len(names):
        raise BadMessage(f"duplicate joint names {names}")
    i = names.index(joint)
    out = {}
    for name in (*required, *optional):
        values = fields[name]
        if len(values) == 0 and name in optional:
            out[name] = 0.0
            continue
        if len(values) != len(names):
            raise BadMessage(f"{name} has {len(values)} values for {len(names)} joint names")
        v = float(values[i])
        if not math.isfinite(v):
            raise BadMessage(f"{name}[{joint}] is {v}")
        out[name] = v
    return out


# --------------------------------------------------------------------------------------------
# plant
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Sample:
    """One sensor sample of the plant at ``stamp_ns``.

    Measured values are what the sensor model reports (quantisation, noise); ``tau`` is the
    torque the amplifier applied over the sensor period that ends at the stamp. The true state
    (theta, q and their rates) is kept for the optional ``plant/state`` topic.
    """

    stamp_ns: int
    theta: float          # measured hub angle, rad
    theta_dot: float      # measured hub rate, rad/s
    tip: float            # measured tip deflection, m
    tip_rate: float       # tip deflection rate, m/s
    tau: float            # applied motor torque, N m
    true_theta: float
    true_q: float
    true_theta_dot: float
    true_q_dot: float
    servo_tick: bool      # True when the stamp is a servo tick (the servo answers these)


class PlantCore:
    """The simulated hardware between two ROS topics: effort commands in, sensor samples out.

    Wraps :class:`flexlink_ros.simulation.Plant` (physics) and
    :class:`flexlink_ros.simulation.Sensor` (measurement), plus what an amplifier does: it holds
    the last torque command (zero-order hold) and drops to zero torque when no command came for
    ``watchdog_timeout`` seconds of plant time.

    Parameters
    ----------
    params : Params
        The parameter set (physics, servo rate, sensor model, effects).
    sensor_rate : float, optional
        Samples per second (Hz). Defaults to ``params.sensor_rate``. In lockstep it must be a
        whole multiple of the servo rate; the plant then takes that many sub-steps of
        ``params.servo.period / N`` per servo period.
    watchdog_timeout : float
        Seconds of plant time without an effort command after which the torque is zero.
    theta0 : float
        Initial hub angle, rad.
    on_model_limit : {"rest", "stop"}
        What happens when the model leaves its validity range (tip beyond
        ``model.max_tip_fraction`` of L, or a state that is not finite): "rest" puts the link
        at rest at the hub's last finite angle with the torque off until the next command
        (:meth:`rest`; counted in ``model_faults``, the reason in ``last_fault``), so no
        input can end the plant; "stop" raises the SimulationError.

    The amplifier's peak torque ``params.actuator.torque_limit`` is always applied: every
    command is clamped to +-torque_limit (:meth:`set_command`).
    """

    def __init__(self, params: Params, sensor_rate: float | None = None,
                 watchdog_timeout: float = 0.1, theta0: float = 0.0,
                 on_model_limit: str = "rest"):
        if on_model_limit not in ("rest", "stop"):
            raise ParameterError("must be rest or stop", field="on_model_limit",
                                 value=on_model_limit)
        self.params = params
        self.on_model_limit = on_model_limit
        self.torque_limit = float(params.actuator.torque_limit)
        self.saturations = 0          # commands clamped to the torque limit
        self.model_faults = 0         # times the model left its validity range (rest)
        self.last_fault = ""
        self._finite_theta = float(theta0)
        self.plant = make_plant(params, theta=theta0)
        self.sensor = make_sensor(params, self.plant)
        self._measure = self.sensor.measure if (self.sensor.active or self.sensor.resolution) \
            else None
        self.phi_L = self.plant.model.integrals.phi_L
        rate = params.sensor_rate if not sensor_rate else float(sensor_rate)
        servo_rate = params.servo.rate
        n = int(round(rate / servo_rate))
        if n < 1 or abs(n * servo_rate - rate) > 1e-9 * rate:
            raise ParameterError(
                f"the sensor rate must be a whole multiple of the servo rate {servo_rate:g} Hz",
                file=params.source, field="sensor.rate", value=rate)
        self.substeps = n
        self.sensor_rate = rate
        self.tick_ns = period_ns(servo_rate, "servo.rate")
        if self.tick_ns % n:
            raise ParameterError("the sensor period is not a whole number of nanoseconds",
                                 file=params.source, field="sensor.rate", value=rate)
        self.sample_ns = self.tick_ns // n
        self.servo_period = params.servo.period      # float seconds, as in simulate()
        self.sample_period = self.servo_period / n if n > 1 else self.servo_period
        self.set_watchdog_timeout(watchdog_timeout)
        self.now_ns = 0                               # plant time of the current state
        self.samples = 0                              # samples emitted by measure()
        self.command = 0.0                            # held torque command, N m
        self.command_ns = 0                           # plant time the held command arrived
        self.commands = 0
        self.watchdog_tripped = False
        self.watchdog_trips = 0

    def set_watchdog_timeout(self, timeout: float) -> None:
        """Change the watchdog time (s of plant time, > 0)."""
        if not (math.isfinite(timeout) and timeout > 0):
            raise ParameterError("must be > 0 s", field="watchdog_timeout", value=timeout)
        self.watchdog_timeout = float(timeout)
        self._watchdog_ns = int(round(timeout * NS_PER_S))

    # -- commands ---------------------------------------------------------------------------
    def set_command(self, tau: float) -> bool:
        """A new torque command (N m, finite), held until the next one; the amplifier clamps
        it to +-torque_limit. Returns True if it was clamped."""
        tau = float(tau)
        applied = min(max(tau, -self.torque_limit), self.torque_limit)
        self.command = applied
        self.command_ns = self.now_ns
        self.commands += 1
        self.watchdog_tripped = False
        if applied != tau:
            self.saturations += 1
            return True
        return False

    def rest(self, reason: str) -> None:
        """The model left its validity range: start it again at rest at the hub's last finite
        angle, torque off (no held command) until the next command arrives. The run after
        this is not physics; ``model_faults`` counts it and ``last_fault`` says why."""
        theta = self.plant.theta if math.isfinite(self.plant.theta) else self._finite_theta
        self.plant = make_plant(self.params, theta=theta)
        if self.params.model.type == "hardware":  # its sensor reads the plant it was made for
            self.sensor = make_sensor(self.params, self.plant)
            self._measure = self.sensor.measure if (self.sensor.active or self.sensor.resolution) \
                else None
        self.commands = 0
        self.command = 0.0
        self.watchdog_tripped = False
        self.model_faults += 1
        self.last_fault = reason

    def _advance(self, tau: float, dt: float) -> None:
        try:
            self.plant.advance(tau, dt)
        except SimulationError as exc:
            if self.on_model_limit == "stop":
                raise
            self.rest(str(exc))
            self.plant.advance(0.0, dt)

    def torque_for(self, interval_ns: int) -> tuple[float, bool]:
        """(torque to apply over the next ``interval_ns``, watchdog newly tripped).

        The held command is applied only while the whole interval ends within the watchdog
        time of its arrival, so the torque is zero from ``command time + watchdog_timeout`` on.
        """
        if self.commands and self.now_ns + interval_ns - self.command_ns <= self._watchdog_ns:
            return self.command, False
        newly = not self.watchdog_tripped and self.commands > 0
        if newly:
            self.watchdog_trips += 1
        self.watchdog_tripped = self.commands > 0
        return 0.0, newly

    # -- time -------------------------------------------------------------------------------
    def measure(self) -> Sample:
        """The sensor sample of the current state (one noise draw per call, as simulate())."""
        p = self.plant
        th, q, w, v = p.theta, p.q, p.theta_dot, p.q_dot
        if math.isfinite(th):
            self._finite_theta = th
        # q2, q2_dot: the second_mode effect (zero without it); the tip sees both modes
        g2 = getattr(p, "tip_gain2", 1.0)  # effects.second_mode.tip_gain
        tip, tip_rate = self.phi_L * (q + g2 * p.q2), self.phi_L * (v + g2 * p.q2_dot)
        if self._measure is not None:
            tm, wm, tipm, tip_rate_m = self._measure(th, w, tip, tip_rate)
        else:
            tm, wm, tipm, tip_rate_m = th, w, tip, tip_rate
        self.samples += 1
        return Sample(self.now_ns, tm, wm, tipm, tip_rate_m, p.tau_applied, th, q, w, v,
                      self.now_ns % self.tick_ns == 0)

    def step(self) -> bool:
        """Advance one sensor period (lockstep). Returns True if the watchdog just tripped."""
        tau, newly = self.torque_for(self.sample_ns)
        self._advance(tau, self.sample_period)
        self.now_ns += self.sample_ns
        return newly

    def step_wall(self, elapsed_ns: int) -> bool:
        """Advance by a measured wall-clock interval (real-time mode)."""
        if elapsed_ns <= 0:
            return False
        tau, newly = self.torque_for(elapsed_ns)
        self._advance(tau, elapsed_ns / NS_PER_S)
        self.now_ns += elapsed_ns
        return newly


# --------------------------------------------------------------------------------------------
# servo
# --------------------------------------------------------------------------------------------

MAX_MEASURED = 1e6   # rad, rad/s: a measured hub angle or rate beyond this is broken input


class ServoCore:
    """The 50 Hz PD servo: tau_k = Kp (theta_c,k - theta_k) - Kd theta_dot_k, held over the tick.

    In lockstep it pairs the measurement and the command of the same tick by stamp
    (:meth:`add_measurement`, :meth:`add_command`) and answers each tick once, in order.
    In real time it uses whatever arrived last (:meth:`latest_torque`).
    """

    window = 64  # unmatched samples kept per side (a tick's pair is never that far apart)

    def __init__(self, kp: float, kd: float, tick_ns: int):
        self.kp = float(kp)
        self.kd = float(kd)
        self.tick_ns = int(tick_ns)
        self._meas: dict[int, tuple[float, float]] = {}
        self._cmd: dict[int, float] = {}
        self.last_ns = -1          # stamp of the last tick answered
        self.latest_meas: tuple[int, float, float] | None = None
        self.latest_cmd: tuple[int, float] | None = None
        self.setpoint: float | None = None   # theta_c of the last torque computed
        self.resets = 0

    def torque(self, theta_c: float, theta: float, theta_dot: float) -> float:
        """The PD law (flexlink_ros.simulation.pd_torque), N m; remembers theta_c."""
        self.setpoint = float(theta_c)
        return pd_torque(self.kp, self.kd, theta_c, theta, theta_dot)

    def reset(self) -> None:
        """Forget every pending sample and answered tick: a new plant started its clock again.

        Never done on a stamp alone (a late duplicate must not make a tick be answered
        twice); the node calls it when the joint_states writer itself started over.
        """
        self._meas.clear()
        self._cmd.clear()
        self.last_ns = -1
        self.resets += 1

    @staticmethod
    def check_measurement(theta: float, theta_dot: float) -> str:
        """'' if a measured (theta, theta_dot) is usable, else why (beyond MAX_MEASURED)."""
        if not (abs(theta) <= MAX_MEASURED and abs(theta_dot) <= MAX_MEASURED):
            return (f"measurement theta {theta:.6g} rad, theta_dot {theta_dot:.6g} rad/s is "
                    f"beyond +-{MAX_MEASURED:g}")
        return ""

    def add_measurement(self, stamp: int, theta: float, theta_dot: float) -> float | None:
        """A joint state; returns tau if it completes the pair of its tick (a measurement
        beyond :meth:`check_measurement` is ignored)."""
        if self.check_measurement(theta, theta_dot):
            return None
        self.latest_meas = (stamp, theta, theta_dot)
        if stamp % self.tick_ns:
            return None  # a sensor sub-step between servo ticks
        if stamp <= self.last_ns:
            return None
        cmd = self._cmd.get(stamp)
        if cmd is None:
            self._store(self._meas, stamp, (theta, theta_dot))
            return None
        return self._answer(stamp, cmd, theta, theta_dot)

    def add_command(self, stamp: int, theta_c: float) -> float | None:
        """A command; returns tau if it completes the pair of its tick (a command beyond the
        contract's bounds, :func:`flexlink_ros.contract.check_command`, is ignored)."""
        if check_command(theta_c):
            return None
        self.latest_cmd = (stamp, theta_c)
        if stamp % self.tick_ns:
            return None
        if stamp <= self.last_ns:
            return None
        meas = self._meas.get(stamp)
        if meas is None:
            self._store(self._cmd, stamp, theta_c)
            return None
        return self._answer(stamp, theta_c, *meas)

    def _store(self, table: dict, stamp: int, value) -> None:
        table[stamp] = value
        if len(table) > self.window:
            del table[min(table)]

    def _answer(self, stamp: int, theta_c: float, theta: float, theta_dot: float) -> float:
        self.last_ns = stamp
        for table in (self._meas, self._cmd):
            for s in [s for s in table if s <= stamp]:
                del table[s]
        return self.torque(theta_c, theta, theta_dot)

    def latest_torque(self) -> float | None:
        """Real-time: tau from the latest measurement and command (None until both arrived)."""
        if self.latest_meas is None or self.latest_cmd is None:
            return None
        return self.torque(self.latest_cmd[1], self.latest_meas[1], self.latest_meas[2])


@dataclass
class PeriodStats:
    """Period jitter of a periodic task: |period - nominal| percentiles, microseconds."""

    nominal_s: float
    times: list = field(default_factory=list)
    keep: int = 100_000

    def add(self, t: float) -> None:
        self.times.append(t)
        if len(self.times) > self.keep:
            del self.times[: len(self.times) - self.keep]

    def summary(self) -> dict:
        """count, period p50, jitter p50/p99/max (us) of the recorded calls."""
        t = np.asarray(self.times, dtype=float)
        if t.size < 3:
            return {"count": int(t.size)}
        periods = np.diff(t)
        jitter = np.abs(periods - self.nominal_s) * 1e6
        return {"count": int(periods.size),
                "period_p50_ms": float(np.percentile(periods, 50) * 1e3),
                "jitter_p50_us": float(np.percentile(jitter, 50)),
                "jitter_p99_us": float(np.percentile(jitter, 99)),
                "jitter_max_us": float(jitter.max())}


# --------------------------------------------------------------------------------------------
# trajectories and the player
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Trajectory:
    """theta_c sampled at the servo ticks (rad) and its rate (rad/s), sample k at k / rate."""

    theta_c: np.ndarray
    theta_c_dot: np.ndarray
    rate: float
    source: str = "<samples>"

    def __len__(self) -> int:
        return int(self.theta_c.size)

    @property
    def max_step(self) -> float:
        """Largest change between consecutive samples, rad."""
        return float(np.max(np.abs(np.diff(self.theta_c)))) if len(self) > 1 else 0.0

    @property
    def duration(self) -> float:
        return (len(self) - 1) / self.rate


MAX_THETA_C = 1e6  # rad: a hub command beyond this is a broken file, not a trajectory


def trajectory_from_samples(t, theta_c, rate: float, theta_c_dot=None,
                            source: str = "<samples>") -> Trajectory:
    """A :class:`Trajectory` on the servo grid from (t, theta_c) samples.

    Samples already on the grid t_k = t_0 + k / rate are used as they are (bit for bit);
    others are interpolated linearly at the grid points from t_0 to the last sample.
    Missing rates are taken by finite differences of theta_c.

    Raises
    ------
    ParameterError
        Empty, mismatched, non-finite or non-increasing samples (naming ``source``).
    """
    def fail(msg, name, value=None):
        raise ParameterError(msg, file=source, field=name, value=value)

    try:
        t = np.asarray(t, dtype=float).ravel()
        theta_c = np.asarray(theta_c, dtype=float).ravel()
        theta_c_dot = None if theta_c_dot is None else np.asarray(theta_c_dot, float).ravel()
    except (TypeError, ValueError) as exc:
        fail(f"samples must be numbers ({exc})", "theta_c")
    if theta_c.size == 0:
        fail("has no samples", "theta_c")
    if t.size != theta_c.size:
        fail(f"t has {t.size} samples but theta_c has {theta_c.size}", "t")
    if theta_c_dot is not None and theta_c_dot.size != theta_c.size:
        fail(f"theta_c_dot has {theta_c_dot.size} samples but theta_c has {theta_c.size}",
             "theta_c_dot")
    for name, a in (("t", t), ("theta_c", theta_c), ("theta_c_dot", theta_c_dot)):
        if a is not None and not np.all(np.isfinite(a)):
            k = int(np.nonzero(~np.isfinite(a))[0][0])
            fail(f"sample {k} is not finite", name, float(a[k]))
    with np.errstate(over="ignore"):   # +-1e308 apart: an overflow to +-inf keeps the sign
        steps = np.diff(t)
    if t.size > 1 and not np.all(steps > 0):
        k = int(np.nonzero(steps <= 0)[0][0]) + 1
        fail(f"times must increase (sample {k})", "t", float(t[k]))
    if np.any(np.abs(theta_c) > MAX_THETA_C):  # absurd angles overflow the interpolation
        k = int(np.nonzero(np.abs(theta_c) > MAX_THETA_C)[0][0])
        fail(f"sample {k} is beyond +-{MAX_THETA_C:g} rad", "theta_c", float(theta_c[k]))
    dt = 1.0 / rate
    with np.errstate(over="ignore", invalid="ignore"):
        rel = t - t[0]
    span = float(rel[-1])
    if not span <= MAX_TRAJECTORY_S:   # its grid would not fit in memory (also inf)
        fail(f"spans {span:g} s, more than {MAX_TRAJECTORY_S:g} s", "t", float(t[-1]))
    grid_k = np.round(rel / dt)
    on_grid = np.all(np.abs(rel - grid_k * dt) <= 1e-6 * dt) and np.all(grid_k == np.arange(t.size))
    if on_grid:
        theta = theta_c.copy()
        dot = theta_c_dot.copy() if theta_c_dot is not None else None
    else:
        n = int(math.floor(rel[-1] / dt + 1e-9)) + 1
        tg = np.arange(n) * dt
        theta = np.interp(tg, rel, theta_c)
        dot = np.interp(tg, rel, theta_c_dot) if theta_c_dot is not None else None
    if dot is None:
        with np.errstate(over="ignore", invalid="ignore"):
            dot = np.gradient(theta, dt) if theta.size > 1 else np.zeros(1)
        if not np.all(np.isfinite(dot)):   # absurd values: the rate overflows
            k = int(np.nonzero(~np.isfinite(dot))[0][0])
            fail(f"the rate of theta_c at sample {k} is not finite", "theta_c",
                 float(theta[k]))
    return Trajectory(theta, dot, float(rate), source)


def check_trajectory(traj: Trajectory) -> str:
    """'' if every point of ``traj`` is within the command bounds of the contract
    (:func:`flexlink_ros.contract.check_command`: angle, rate, and the rate between samples),
    else the reason naming the first bad sample."""
    theta, dot = traj.theta_c, traj.theta_c_dot
    bad = np.nonzero(~(np.abs(theta) <= MAX_COMMAND_ANGLE))[0]
    if bad.size:
        k = int(bad[0])
        return f"sample {k}: {check_command(float(theta[k]))}"
    bad = np.nonzero(~(np.abs(dot) <= MAX_COMMAND_RATE))[0]
    if bad.size:
        k = int(bad[0])
        return f"sample {k}: {check_command(float(theta[k]), float(dot[k]))}"
    if len(traj) > 1:
        steps = np.abs(np.diff(theta)) * traj.rate
        bad = np.nonzero(steps > MAX_COMMAND_RATE)[0]
        if bad.size:
            k = int(bad[0]) + 1
            return (f"sample {k}: theta_c changes at {steps[k - 1]:.6g} rad/s, beyond "
                    f"+-{MAX_COMMAND_RATE:g} rad/s")
    return ""


def load_trajectory_file(path: str | Path, rate: float) -> Trajectory:
    """Read a trajectory file: JSON with "t" and "theta_c" lists, or CSV t,theta_c.

    The JSON may hold the lists at the top level (``flexlink optimize --json``) or under
    ``"series"`` or ``"trajectory"``; an optional ``"theta_c_dot"`` list gives the rates.
    The CSV has the columns t,theta_c[,theta_c_dot], an optional header line, s and rad.

    Raises
    ------
    ParameterError
        Missing or unreadable file, bad format, bad samples (names the file and field).
    """
    path = Path(path)
    src = str(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ParameterError("trajectory file not found", file=src) from None
    except OSError as exc:
        raise ParameterError(f"cannot read the trajectory file: {exc.strerror}", file=src) from None
    if path.suffix.lower() == ".json" or text.lstrip().startswith("{"):
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ParameterError(f"not valid JSON at line {exc.lineno}: {exc.msg}",
                                 file=src) from None
        body = doc
        if isinstance(doc, dict) and "theta_c" not in doc:
            body = doc.get("series") or doc.get("trajectory") or {}
        if not isinstance(body, dict) or "t" not in body or "theta_c" not in body:
            raise ParameterError('needs lists "t" (s) and "theta_c" (rad)', file=src,
                                 field="theta_c")
        return trajectory_from_samples(body["t"], body["theta_c"], rate,
                                       body.get("theta_c_dot"), source=src)
    rows: list[list[float]] = []
    header_seen = False
    for lineno, row in enumerate(csv.reader(text.splitlines()), 1):
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        try:
            rows.append([float(x) for x in row])
        except ValueError:
            if rows or header_seen:  # only the first line may be a header
                raise ParameterError(f"line {lineno} is not numbers: {','.join(row)}",
                                     file=src) from None
            header_seen = True
    if not rows:
        raise ParameterError("no samples (expected CSV lines t,theta_c)", file=src)
    widths = {len(r) for r in rows}
    if len(widths) != 1 or min(widths) < 2 or max(widths) > 3:
        raise ParameterError("every line must have 2 or 3 columns: t,theta_c[,theta_c_dot]",
                             file=src)
    a = np.array(rows)
    return trajectory_from_samples(a[:, 0], a[:, 1], rate, a[:, 2] if a.shape[1] == 3 else None,
                                   source=src)


class PlayerCore:
    """Plays a :class:`Trajectory` one sample per servo tick, with start/stop and holds.

    States: ``holding`` (not started: holds the trajectory's first value, or ``hold_value``
    when there is none), ``playing``, ``paused`` (stopped mid-way: holds the last value
    sent), ``done`` (holds the last sample). The output never jumps by more than one sample's
    step because of the player itself: ``start`` after ``stop`` resumes where it stopped, and a
    trajectory that does not begin at the value being held is kept back (held value
    unchanged, start refused with the reason) rather than played with a jump.
    """

    def __init__(self, hold_value: float = 0.0):
        self.traj: Trajectory | None = None
        self.state = "holding"
        self.index = 0
        self.held = float(hold_value)
        self.last: float | None = None   # last value handed out by next()
        self.blocked = ""               # why start is refused for the loaded trajectory

    def _tolerance(self, traj: Trajectory) -> float:
        return max(traj.max_step, 1e-9 * max(1.0, abs(traj.theta_c[0])))

    def load(self, traj: Trajectory) -> str:
        """Take a new trajectory (the player is then ``holding``); returns what happened."""
        self.traj, self.index, self.state = traj, 0, "holding"
        first = float(traj.theta_c[0])
        if self.last is None or abs(first - self.last) <= self._tolerance(traj):
            self.held, self.blocked = first, ""
            return f"loaded {len(traj)} samples ({traj.duration:.2f} s) from {traj.source}"
        self.held = self.last
        self.blocked = (f"the trajectory from {traj.source} starts at {first:.6g} rad but the "
                        f"command is at {self.last:.6g} rad: playing it would jump by "
                        f"{abs(first - self.last):.6g} rad (more than one sample step, "
                        f"{traj.max_step:.3g} rad); holding {self.last:.6g} rad")
        return "loaded, but " + self.blocked

    def start(self) -> tuple[bool, str]:
        """Start (or resume) playback; (accepted, message)."""
        if self.traj is None:
            return False, "no trajectory loaded"
        if self.state == "playing":
            return True, "already playing"
        if self.state == "paused":
            self.state = "playing"
            return True, f"resumed at sample {self.index} of {len(self.traj)}"
        if self.state == "done":
            if abs(float(self.traj.theta_c[0]) - self.held) > self._tolerance(self.traj):
                return False, (f"the trajectory ended at {self.held:.6g} rad and starts at "
                               f"{float(self.traj.theta_c[0]):.6g} rad: replaying it would jump; "
                               "load a trajectory that starts at the held value")
            self.index, self.state = 0, "playing"
            return True, "replaying from the start"
        if self.blocked:
            return False, self.blocked
        self.index, self.state = 0, "playing"
        return True, f"playing {len(self.traj)} samples"

    def rejoin(self, value: float, what: str = "the hub's measured angle") -> str:
        """A restarted player joins a running loop whose own last command it cannot see: hold
        ``value`` (the servo's last setpoint, else the hub's measured angle; ``what`` says
        which) and play a loaded trajectory only if it starts within one sample step of it
        (else ``start`` is refused with the reason)."""
        self.state, self.index = "holding", 0
        self.held = self.last = float(value)
        self.blocked = ""
        if self.traj is not None:
            first = float(self.traj.theta_c[0])
            if abs(first - self.held) > self._tolerance(self.traj):
                self.blocked = (f"joined a running loop at {self.held:.6g} rad; "
                                f"the trajectory from {self.traj.source} starts at "
                                f"{first:.6g} rad: playing it would jump; holding "
                                f"{self.held:.6g} rad")
        return f"holding {what} {self.held:.6g} rad" + (
            f" ({self.blocked})" if self.blocked else "")

    def stop(self) -> tuple[bool, str]:
        """Stop playback and hold the last value sent; (accepted, message)."""
        if self.state != "playing":
            return True, f"not playing ({self.state})"
        self.state = "paused"
        if self.last is not None:
            self.held = self.last
        return True, f"stopped at sample {self.index}, holding {self.held:.6g} rad"

    def next(self) -> tuple[float, float]:
        """(theta_c, theta_c_dot) for the next servo tick."""
        if self.state == "playing":
            k = self.index
            value = float(self.traj.theta_c[k])
            rate = float(self.traj.theta_c_dot[k])
            self.index = k + 1
            if self.index >= len(self.traj):
                self.state = "done"
                self.held = value
        else:
            value, rate = self.held, 0.0
        self.last = value
        return value, rate


# --------------------------------------------------------------------------------------------
# the whole lockstep loop, offline
# --------------------------------------------------------------------------------------------

@dataclass
class ReferenceRun:
    """Every message a lockstep run publishes, as arrays (one row per message)."""

    sample_ns: np.ndarray     # joint_states stamps
    position: np.ndarray      # (n, 2) [theta, tip]
    velocity: np.ndarray      # (n, 2) [theta_dot, tip_rate]
    effort: np.ndarray        # (n,) applied torque
    tick_ns: np.ndarray       # command / effort_command stamps
    theta_c: np.ndarray
    theta_c_dot: np.ndarray
    tau: np.ndarray           # effort_command values


def reference_run(params: Params, theta_c, duration: float, sensor_rate: float | None = None,
                  theta0: float = 0.0) -> ReferenceRun:
    """Play ``theta_c`` (one sample per servo tick) through the cores as the lockstep graph does.

    With the sensor at the servo rate this is :func:`flexlink_ros.simulation.simulate`
    step for step (same Plant, Sensor draws and pd_torque). With a faster sensor the plant
    takes N = sensor_rate / servo_rate calls ``plant.advance(tau_k, period / N)`` per servo
    period and draws sensor noise at every sub-step; the servo uses the sample at each tick.

    Returns
    -------
    ReferenceRun
        The joint_states, command and effort_command streams the graph would publish.
    """
    core = PlantCore(params, sensor_rate, theta0=theta0)
    servo = ServoCore(params.servo.kp, params.servo.kd, core.tick_ns)
    n_ticks = int(round(duration / params.servo.period))
    cmd = command_samples(theta_c, n_ticks)
    samples, ticks, cmds, taus = [], [], [], []
    player = PlayerCore()
    player.load(trajectory_from_samples(np.arange(cmd.size) * params.servo.period, cmd,
                                        params.servo.rate))
    player.start()
    for k in range(n_ticks + 1):
        s = core.measure()
        samples.append(s)
        theta_c_k, theta_c_dot_k = player.next()
        tau = servo.torque(theta_c_k, s.theta, s.theta_dot)
        ticks.append(s.stamp_ns)
        cmds.append((theta_c_k, theta_c_dot_k))
        taus.append(tau)
        if k == n_ticks:
            break
        core.set_command(tau)
        for j in range(core.substeps):
            core.step()
            if j < core.substeps - 1:
                samples.append(core.measure())
    c = np.array(cmds)
    return ReferenceRun(
        sample_ns=np.array([s.stamp_ns for s in samples], dtype=np.int64),
        position=np.array([(s.theta, s.tip) for s in samples]),
        velocity=np.array([(s.theta_dot, s.tip_rate) for s in samples]),
        effort=np.array([s.tau for s in samples]),
        tick_ns=np.array(ticks, dtype=np.int64), theta_c=c[:, 0], theta_c_dot=c[:, 1],
        tau=np.array(taus))
