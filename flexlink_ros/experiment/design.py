"""Design the command that best tells competing hypotheses apart.

Criterion (Gaussian output noise, independent samples). For hypotheses i, j predicting the
measured signals y_i^s[k], y_j^s[k] (s: hub angle, tip deflection) under the same command,

    D_ij = sum_s sum_k (y_i^s[k] - y_j^s[k])^2 / sigma_s^2

is twice the Kullback-Leibler distance between their output distributions: the expected
log-likelihood gain of the right model over the wrong one is D_ij / 2. The diagnosis refits
the nominal model's physical parameters before it tries any effect, so a difference that such
a refit absorbs tells nothing: with the noise-weighted output sensitivities S (columns: the
nuisance parameters of :data:`NUISANCE`, on the base model) the difference is projected on the
complement of span(S) first (``nuisance=True``). The design maximises a soft minimum over the
pairs of log D_ij (temperature ``softmin``, in log units), so the worst-told pair counts most.

After recordings already made (``prior``: their commands), a command's D_ij is that of all
of them together with it, the outputs stacked and the nuisance projected out of all at once
(one refit over every recording, as the diagnosis makes it). :func:`undetected_hypotheses`
scales each effect to the magnitude whose prior D equals the finder's detection level
(:func:`undetected_level`): the largest those recordings cannot yet rule out. A hypothesis
with alternatives (a family of shapes) scores the mean D over its members.

Detection criterion (``criterion="detection"``): for each effect member k (a shape and a
magnitude of the prior, :func:`magnitude_prior`) the probability that the finder accepts it,
P_k = Phi((D_k - L) / (2 sqrt(D_k))), D_k its distance to the base and L the finder's level
(``detection_factor`` x :func:`undetected_level`); the criterion is the mean over effects of
the mean P_k over their members, the expected share of the effects the finder would name.

D-optimal criterion (``criterion="d-optimal"``, for parameters a fit left weakly identified):
log det F, F = J^T J the Fisher information of the logarithms of ``parameters`` under the same
Gaussian noise (J: noise-weighted output sensitivities of the base model), after the nuisance
parameters the fit also frees are projected out (Ds-optimality); F^-1 bounds the relative
parameter errors (Cramer-Rao), reported per parameter.

Command: a start command plus theta_c from piecewise-constant rates u on ``intervals`` equal
intervals of the duration (as the optimizer's designs). Constraints, checked by simulation of
every hypothesis: |tau| <= torque limit, |tip| <= tip limit, |theta_c| <= travel, and (on the
command) |theta_c_dot| <= the player's rate bound (contract.MAX_COMMAND_RATE). During the
search they are a quadratic penalty; the answer is then scaled down (bisection on a factor of
u) until every hypothesis meets all of them.

Gradients: the criterion runs through stick-slip friction events (not smooth: it jumps where
the hub starts or stops sticking), so they are central finite differences with a large step
(``fd_step``). Every hypothesis that differs from a merged base only in vectorised fields
(nominal, stiction, tilt, cogging) runs with all perturbed commands and the nuisance
sensitivities in one :func:`flexlink_ros.simulation.batch.simulate_batch` call; the others
(input delay, backlash, second mode) one batch each, which falls back to one simulation per
member.
Start: the best feasible comparison command (standard manoeuvres, PRBS, chirp) or, with
``primitives`` (by default for the detection criterion), the structured commands of
:func:`primitive_commands`; the design is that command plus the piecewise-linear correction
from_rates(u), u = 0 at the start, so the search can only improve on its best start.
Optimiser: projected steepest descent on the penalised objective; each iteration tries three
step lengths along the gradient and the 2N difference points themselves (one batch) and
takes the best; it stops when none improves.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..contract import MAX_COMMAND_RATE
from ..errors import FlexlinkError, SimulationError
from ..simulation import from_rates, min_jerk, step
from ..simulation.batch import simulate_batch
from .hypotheses import ExperimentError, Hypothesis, _variant, scaled_effect_values

DEG = math.pi / 180.0
#: Nominal parameters the diagnosis refits before any effect (candidates.base_free).
NUISANCE = ("actuator.inertia", "actuator.viscous", "link.stiffness_scale",
            "link.structural_damping", "link.tip_mass")
#: Sensor noise used when neither the report nor the parameter file gives any (rad, m).
DEFAULT_NOISE = {"theta": 3e-4, "tip": 2e-4}
SIGNALS = ("theta", "tip")
#: Relative step of the finite-difference sensitivities of a reference model's refitted fields
#: (Hypothesis.refit; small: a mode's frequency shifts its phase over the whole record)
REFIT_STEP = 1e-3
#: A torque-saturation hypothesis with its limit above (1 - this) x the torque budget cannot be
#: told from the base within the budget (ExperimentDesign sets it aside).
SATURATION_MARGIN = 0.02
#: The design criteria: tell hypotheses apart, make the finder accept each effect against the
#: base (expected detection), or pin down weakly identified parameters.
CRITERIA = ("discrimination", "detection", "d-optimal")
#: Detection criterion: the finder's effective acceptance level, in units of the theoretical
#: level of :func:`undetected_level`. The finder's null replicas, held-out check and share
#: rule ask for more than the BIC alone: on the hardware-grade plant the standard three name a
#: 0.1 to 0.2 ms delay (D about 4 x that level by the model) in 2 of 3 seeds and a 0.2 to
#: 0.3 mN m cogging ripple (D about 1.5 to 2.5 x) in 3 of 3 (docs/experiment.md).
DETECTION_FACTOR = 3.0


@dataclass
class ExperimentProblem:
    """Settings of a design (SI units).

    torque_limit : N m, |tau| bound (None: the peak |tau| of the standard 90 deg step on the
        base model, capped by an amplifier limit the model has).
    tip_limit : m, |tip| bound (None: 0.1 L, the one-mode model's range).
    travel : rad, |theta_c| bound.
    """

    duration: float = 6.0
    intervals: int = 12
    torque_limit: float | None = None
    tip_limit: float | None = None
    travel: float = math.pi / 2
    max_rate: float = 1.0            # rad/s, bound on each correction rate u
    #: rad/s, bound on the command's own rate (its theta_c_dot and its change between
    #: samples): the player refuses a trajectory beyond contract.MAX_COMMAND_RATE
    command_rate_limit: float = MAX_COMMAND_RATE
    softmin: float = 0.5             # temperature of the soft minimum, log units
    nuisance: bool = True
    max_iterations: int = 5
    starts: int = 1                  # descents, from the best feasible comparisons in turn
    seed: int = 0
    penalty: float = 200.0
    fd_step: float = 0.25            # rad/s, central-difference step on u (large: the
    #                                  criterion jumps where the hub starts or stops sticking)
    criterion: str = "discrimination"   # one of CRITERIA
    #: detection: the acceptance level in units of undetected_level (DETECTION_FACTOR)
    detection_factor: float = DETECTION_FACTOR
    #: also start the search from the structured commands of primitive_commands (None: for
    #: the detection criterion only; the descent is local, so a better start need not end
    #: better, and the discrimination designs keep their starts and their time)
    primitives: bool | None = None
    #: sensor-noise draws played through the loop per command (0: noise-free loop)
    loop_noise_draws: int = 0
    parameters: tuple[str, ...] = ()    # d-optimal: dotted names of the parameters to pin down

    def check(self) -> None:
        def bad(name, value, why):
            raise ExperimentError(f"{name} {value!r}: {why}")
        if not (math.isfinite(self.duration) and 1.0 <= self.duration <= 60.0):
            bad("duration", self.duration, "must be between 1 and 60 s")
        if not (isinstance(self.intervals, int) and 2 <= self.intervals <= 200):
            bad("intervals", self.intervals, "must be an integer from 2 to 200")
        if self.torque_limit is not None and not (math.isfinite(self.torque_limit)
                                                  and self.torque_limit > 0):
            bad("torque_limit", self.torque_limit, "must be > 0 N m")
        if self.tip_limit is not None and not (math.isfinite(self.tip_limit)
                                               and self.tip_limit > 0):
            bad("tip_limit", self.tip_limit, "must be > 0 m")
        if not (math.isfinite(self.travel) and self.travel > 0):
            bad("travel", self.travel, "must be > 0 rad")
        if not (math.isfinite(self.max_rate) and self.max_rate > 0):
            bad("max_rate", self.max_rate, "must be > 0 rad/s")
        if not self.command_rate_limit > 0:
            bad("command_rate_limit", self.command_rate_limit, "must be > 0 rad/s")
        if not (math.isfinite(self.softmin) and self.softmin > 0):
            bad("softmin", self.softmin, "must be > 0")
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 0):
            bad("max_iterations", self.max_iterations, "must be an integer >= 0")
        if not (isinstance(self.starts, int) and self.starts >= 1):
            bad("starts", self.starts, "must be an integer >= 1")
        if not (isinstance(self.loop_noise_draws, int) and 0 <= self.loop_noise_draws <= 64):
            bad("loop_noise_draws", self.loop_noise_draws, "must be an integer from 0 to 64")
        if not (math.isfinite(self.detection_factor) and self.detection_factor > 0):
            bad("detection_factor", self.detection_factor, "must be > 0")
        if self.criterion not in CRITERIA:
            bad("criterion", self.criterion, f"must be one of {', '.join(CRITERIA)}")
        if self.criterion == "d-optimal" and not self.parameters:
            bad("parameters", list(self.parameters), "the d-optimal criterion needs the "
                "parameters to pin down (e.g. actuator.viscous,link.structural_damping)")


@dataclass
class CommandScore:
    """The discrimination of one command and the constraints it meets."""

    name: str
    criterion: float                 # soft-min over pairs of log D_ij
    min_distance: float              # min over pairs of D_ij (2 KL), 1
    worst_pair: tuple[str, str]
    distances: dict[str, float]      # 'a|b' -> D_ij
    peak_torque: float               # N m, max over hypotheses
    peak_tip: float                  # m
    peak_theta_c: float              # rad
    feasible: bool
    #: d-optimal: predicted relative standard error of each parameter, sqrt(diag F^-1)
    stderr: dict[str, float] = field(default_factory=dict)
    #: detection: each effect's predicted probability of being named (mean over its members)
    detection: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = {"name": self.name, "criterion": self.criterion,
             "min_distance": self.min_distance, "worst_pair": list(self.worst_pair),
             "distances": dict(self.distances), "peak_torque_nm": self.peak_torque,
             "peak_tip_m": self.peak_tip, "peak_theta_c_rad": self.peak_theta_c,
             "feasible": self.feasible}
        if self.stderr:
            d["predicted_relative_stderr"] = dict(self.stderr)
        if self.detection:
            d["detection_probability"] = dict(self.detection)
        return d

    def line(self) -> str:
        """One line: the criterion and what limits it."""
        if self.stderr:
            worst = max(self.stderr, key=self.stderr.get)
            return (f"log det F {self.criterion:.3f}, predicted relative stderr "
                    + ", ".join(f"{k} {100 * v:.3g} %" for k, v in self.stderr.items())
                    + f" (worst {worst})")
        if self.detection:
            return (f"expected detection {self.criterion:.3f} ("
                    + ", ".join(f"{k} {v:.2f}" for k, v in self.detection.items()) + ")")
        return (f"criterion {self.criterion:.3f}, min D {self.min_distance:.3g} "
                f"({self.worst_pair[0]} vs {self.worst_pair[1]})")


@dataclass
class ExperimentResult:
    """A designed experiment: the command, its score and the comparison commands' scores."""

    t: np.ndarray
    theta_c: np.ndarray
    u: np.ndarray
    score: CommandScore
    comparisons: list[CommandScore]
    hypotheses: list[Hypothesis]
    noise: dict[str, float]
    torque_limit: float
    tip_limit: float
    travel: float
    duration: float
    rate: float
    iterations: int
    evaluations: int
    scale: float                     # the factor applied to u to meet the constraints
    design_time_s: float
    gradient: str = "finite_difference (forward, batched through simulate_batch)"
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON form; ``t`` and ``theta_c`` at the top level as `flexlink optimize --json`
        writes them, so the player and `flexlink bag simulate --trajectory-file` play it."""
        return {"model": "experiment", "success": self.score.feasible,
                "message": "designed" if self.score.feasible else "constraints not met",
                "tf_s": self.duration, "rate_hz": self.rate, "intervals": int(self.u.size),
                "target_rad": float(self.theta_c[-1]),
                "t": self.t, "theta_c": self.theta_c,
                "theta_c_dot": np.gradient(self.theta_c, 1.0 / self.rate), "u": self.u,
                "criterion": self.score.as_dict(),
                "comparisons": [c.as_dict() for c in self.comparisons],
                "hypotheses": [h.as_dict() for h in self.hypotheses],
                "noise": dict(self.noise), "torque_limit_nm": self.torque_limit,
                "tip_limit_m": self.tip_limit, "travel_rad": self.travel,
                "iterations": self.iterations, "evaluations": self.evaluations,
                "scale": self.scale, "solve_time_s": self.design_time_s,
                "gradient": self.gradient, **self.extra}

    def summary(self) -> str:
        s = self.score
        what = (f"{len(self.hypotheses)} hypotheses" if not s.stderr else
                f"d-optimal on {len(s.stderr)} parameters")
        lines = [f"experiment: {self.duration:g} s, {self.u.size} rate intervals, "
                 f"{what}, {self.design_time_s:.1f} s "
                 f"({self.iterations} iterations, {self.evaluations} simulations)",
                 f"  design: {s.line()}, peak torque {s.peak_torque:.3f} "
                 f"N m of {self.torque_limit:.3f}, peak tip {s.peak_tip * 1000:.1f} mm"]
        for c in self.comparisons:
            lines.append(f"  {c.name}: {c.line()}")
        for name, why in (self.extra.get("untestable") or {}).items():
            lines.append(f"  set aside: {name} ({why})")
        return "\n".join(lines)


# -- comparison commands -------------------------------------------------------------------

def standard_commands(duration: float, rate: float, slew: np.ndarray | None = None
                      ) -> dict[str, np.ndarray]:
    """The standard manoeuvres: 90 deg step, the 2 s optimized slew (samples given), 45 deg
    minimum-jerk move in 2 s; each held to ``duration``."""
    n = int(round(duration * rate)) + 1
    out = {"step90": step(math.pi / 2, duration, rate)}
    if slew is not None:
        s = np.full(n, float(slew[-1]))
        m = min(n, len(slew))
        s[:m] = slew[:m]
        out["slew90_2s"] = s
    out["minjerk45"] = min_jerk(math.pi / 4, 2.0, duration, rate)
    return out


def prbs(amplitude: float, duration: float, rate: float, seed: int = 0,
         hold: float = 0.2) -> np.ndarray:
    """A pseudo-random binary command +-amplitude (idinput-style), switching on a ``hold`` s
    clock with probability 1/2, starting from 0 and ending back at 0 for the last hold."""
    rng = np.random.default_rng(seed)
    n = int(round(duration * rate)) + 1
    k = max(1, int(round(hold * rate)))
    level, out = 1.0, np.empty(n)
    for i in range(0, n, k):
        if i and rng.uniform() < 0.5:
            level = -level
        out[i:i + k] = level
    out[0] = 0.0
    out[-k:] = 0.0
    return amplitude * out


def chirp(amplitude: float, duration: float, rate: float, f0: float = 0.1,
          f1: float = 5.0) -> np.ndarray:
    """A linear-frequency sine sweep f0 -> f1 Hz of the command, amplitude rad (faded in and
    out over 0.5 s so the command starts and ends at rest)."""
    t = np.arange(int(round(duration * rate)) + 1) / rate
    ph = 2 * math.pi * (f0 * t + 0.5 * (f1 - f0) / duration * t ** 2)
    env = np.clip(np.minimum(t, duration - t) / 0.5, 0.0, 1.0)
    return amplitude * env * np.sin(ph)


def _faded(t: np.ndarray, length: float, fade: float = 0.5) -> np.ndarray:
    return np.clip(np.minimum(t, length - t) / fade, 0.0, 1.0)


def _primitive(kind: str, length: float, rate: float, travel: float) -> np.ndarray:
    """One structured segment of ``length`` s from rest at 0 (samples at ``rate``)."""
    t = np.arange(int(round(length * rate)) + 1) / rate
    if kind == "reverse_move":        # to -travel: the side and sign the standard moves miss
        s = np.clip(t / min(2.0, length / 2), 0.0, 1.0)
        return -travel * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
    if kind == "hf_sine":             # 15 Hz: near the higher modes, far above the first
        return travel * _faded(t, length) * np.sin(2 * math.pi * 15.0 * t)
    if kind == "hf_chirp":            # 5 to 25 Hz (the servo's Nyquist rate)
        ph = 2 * math.pi * (5.0 * t + 0.5 * 20.0 / length * t ** 2)
        return travel * _faded(t, length) * np.sin(ph)
    if kind == "lf_chirp":            # 0.1 to 5 Hz: across the first mode, many reversals
        ph = 2 * math.pi * (0.1 * t + 0.5 * 4.9 / length * t ** 2)
        return travel * _faded(t, length) * np.sin(ph)
    if kind == "slow_triangle":       # constant rates, reversing through zero rate
        return travel * _faded(t, length, 0.3) * (2 / math.pi) * np.arcsin(
            np.sin(2 * math.pi * t / length))
    if kind == "stairs":              # rest-to-rest moves: a breakaway at every start
        out, pos, k, move = np.zeros(t.size), 0.0, 0, length / 12
        for t0 in np.arange(0.2, length - 2 * move, 2 * move):
            target = travel * (1 if k % 2 == 0 else -1) / 4
            s = np.clip((t - t0) / move, 0.0, 1.0)
            out += (target - pos) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
            pos, k = target, k + 1
        return out
    raise ExperimentError(f"unknown primitive {kind!r}")


#: Structured commands the search also starts from: single kinds over the whole duration and
#: two kinds one after the other (first half, second half), so one recording can hold the
#: high-frequency content a higher mode or a delay needs and the large slow reversal that
#: breakaway, tilt and cogging need.
PRIMITIVES = (("reverse_move",), ("hf_sine",), ("hf_chirp",), ("lf_chirp",), ("slow_triangle",),
              ("stairs",), ("hf_chirp", "reverse_move"), ("hf_sine", "reverse_move"),
              ("hf_chirp", "stairs"), ("hf_chirp", "lf_chirp"), ("stairs", "reverse_move"))


def primitive_commands(duration: float, rate: float, travel: float, fit=None
                       ) -> dict[str, np.ndarray]:
    """The structured commands of :data:`PRIMITIVES`, each from rest at 0, within +-travel,
    ``duration`` s at ``rate``.

    ``fit``, optional: a function of a command (``duration`` long) returning the factor that
    brings it within the limits; each half of a two-part command is then scaled by it on its
    own (a 25 Hz chirp and a 1 Hz move differ in the amplitude the tip bound allows) before
    the halves are joined. Without it the commands are at full travel, to be scaled whole.
    """
    n = int(round(duration * rate)) + 1

    def part(kind, length):
        c = _primitive(kind, length, rate, travel)
        return c * fit(_fit_length(c, n)) if fit is not None else c
    out = {}
    for parts in PRIMITIVES:
        if len(parts) == 1:
            out[parts[0]] = _fit_length(_primitive(parts[0], duration, rate, travel), n)
            continue
        half = 0.5 * duration
        a = part(parts[0], half)
        b = part(parts[1], duration - half)
        c = np.concatenate([a, a[-1] + b[1:]])
        out["+".join(parts)] = np.clip(_fit_length(c, n), -travel, travel)
    return out


# -- the design ----------------------------------------------------------------------------

class ExperimentDesign:
    """The hypotheses, the noise and the constraints, and the criterion of any commands."""

    def __init__(self, hypotheses: list[Hypothesis], noise: dict[str, float],
                 problem: ExperimentProblem, prior: list[np.ndarray] | None = None):
        problem.check()
        self.d_optimal = problem.criterion == "d-optimal"
        if self.d_optimal:   # the information is that of the base model's parameters
            hypotheses = hypotheses[:1]
            for name in problem.parameters:
                try:
                    float(hypotheses[0].params.get(name))
                except (KeyError, AttributeError, TypeError, ValueError, FlexlinkError):
                    raise ExperimentError(f"parameter {name!r}: not a numeric field of the "
                                          "model (dotted name, e.g. actuator.viscous)") from None
        elif len(hypotheses) < 2:
            raise ExperimentError("need at least two hypotheses to tell apart")
        rates = {h.params.servo.rate for h in hypotheses}
        if len(rates) != 1:
            raise ExperimentError(f"the hypotheses disagree on the servo rate: {sorted(rates)}")
        self.hyps = hypotheses
        self.problem = problem
        self.base = hypotheses[0].params
        self.rate = self.base.servo.rate
        self.n = int(round(problem.duration * self.rate))
        sig = {s: float(noise.get(s) or DEFAULT_NOISE[s]) for s in SIGNALS}
        if any(not (math.isfinite(v) and v > 0) for v in sig.values()):
            raise ExperimentError(f"noise levels must be > 0: {sig}")
        self.noise = sig
        #: rate sensor noise in the loop (loop_noise_draws): the report's, else 10 x theta's
        self.rate_noise = float(noise.get("theta_dot") or 10.0 * sig["theta"])
        self.tip_limit = problem.tip_limit or 0.1 * self.base.link.length
        self.evaluations = 0
        self.torque_limit = problem.torque_limit or self._default_torque_limit()
        # a saturation limit at or above the torque budget is never reached by a command
        # within it: that hypothesis predicts exactly the base's outputs (D = 0 whatever the
        # command), so it is set aside, named, instead of flattening the soft minimum
        self.untestable: dict[str, str] = {}
        if not self.d_optimal:
            kept = [hypotheses[0]]
            for h in hypotheses[1:]:
                sat = h.params.effects.get("torque_saturation")
                if sat and "torque_saturation" not in self.base.effects and \
                        float(sat["limit"]) >= self.torque_limit * (1 - SATURATION_MARGIN):
                    self.untestable[h.name] = (
                        f"saturation limit {float(sat['limit']):.4g} N m is within "
                        f"{100 * SATURATION_MARGIN:g} % of the torque limit "
                        f"{self.torque_limit:.4g} N m or above it: no command within the "
                        "budget can show it")
                    continue
                kept.append(h)
            if len(kept) < 2:
                raise ExperimentError("nothing to tell apart within the limits: "
                                      + "; ".join(f"{k}: {v}" for k, v in self.untestable.items()))
            self.hyps = hypotheses = kept
        self.detection = problem.criterion == "detection"
        # detection: only base vs each effect (is it accepted?), not effect vs effect
        self.pairs = [(0, j) for j in range(1, len(hypotheses))] if self.detection else \
            [(i, j) for i in range(len(hypotheses)) for j in range(i + 1, len(hypotheses))]
        # a hypothesis with alternatives is a family (one effect, shapes it may have): every
        # member is simulated and a pair's D is the mean over its members' pairs
        self.flat, self.family = [], []
        for f, h in enumerate(hypotheses):
            for m in [h] + list(h.alternatives):
                self.flat.append(Hypothesis(h.name, m.params, h.effect, m.values))
                self.family.append(f)
        self._flat_pairs = [[(i, j) for i in range(len(self.flat)) for j in range(len(self.flat))
                             if self.family[i] == a and self.family[j] == b]
                            for a, b in self.pairs]
        # detection against a reference model (Hypothesis.reference): the reference and its
        # refitted fields' perturbations are simulated too (family -1: in no pair of their
        # own); pair -> (reference's flat index, [(perturbed flat index, step)])
        self._conditional: dict[int, tuple[int, list[tuple[int, float]]]] = {}
        for p, (a, b) in enumerate(self.pairs):
            h = hypotheses[b]
            if h.reference is None:
                continue
            if not self.detection:
                raise ExperimentError(f"hypothesis {h.name}: a reference model needs the "
                                      "detection criterion")
            ref = h.reference
            k0 = len(self.flat)
            self.flat.append(Hypothesis(ref.name, ref.params, ref.effect, ref.values))
            self.family.append(-1)
            perturbed = []
            for f in h.refit:
                v = float(ref.params.get(f))
                step = REFIT_STEP * v if v != 0 else REFIT_STEP
                self.flat.append(Hypothesis(ref.name, ref.params.replace({f: v + step}),
                                            ref.effect, ref.values))
                self.family.append(-1)
                perturbed.append((len(self.flat) - 1, step))
            self._conditional[p] = (k0, perturbed)
            names = [x.name for x in hypotheses]
            if ref.name in names:   # named against its reference's family
                self.pairs[p] = (names.index(ref.name), b)
        # the recordings already made (their commands, fitted to the design's length): a
        # command's D is then that of all of them together with it, the nuisance refitted
        # jointly, as the diagnosis of every recording sees it
        self.prior = [_fit_length(np.asarray(c, dtype=float), self.n + 1) for c in prior or ()]
        self._prior_out = None
        #: detection: D at which the finder accepts an effect on all the recordings
        self.detection_level = problem.detection_factor * undetected_level(
            (len(self.prior) + 1) * (self.n + 1) * len(SIGNALS))

    def _default_torque_limit(self) -> float:
        cmd = step(math.pi / 2, self.problem.duration, self.rate)
        res = simulate_batch(self.base, cmd, self.problem.duration)
        lim = float(np.max(np.abs(res.tau)))
        if "torque_saturation" in self.base.effects:
            lim = min(lim, float(self.base.effects["torque_saturation"]["limit"]))
        return lim

    def command(self, u: np.ndarray) -> np.ndarray:
        return from_rates(u, self.problem.duration, self.problem.duration, self.rate)

    # outputs ---------------------------------------------------------------------------
    def _plan(self):
        """Split the hypotheses: those that differ from a merged base only in vectorised
        fields run in one simulate_batch call (with the nuisance perturbations); the rest
        one batch each."""
        from ..simulation.batch import BATCH_EFFECTS, VECTOR_FIELDS
        base = self.base
        merged = {}
        if any("stiction" in h.params.effects for h in self.flat):
            merged["effects.stiction.breakaway"] = base.actuator.coulomb
        if any("gravity" in h.params.effects for h in self.flat):
            merged["effects.gravity.tilt"] = 0.0
        cog = [h.params.effects["cogging"] for h in self.flat if "cogging" in h.params.effects]
        if cog and len({c["cycles_per_rev"] for c in cog}) == 1:
            merged.update({"effects.cogging.amplitude": 0.0,
                           "effects.cogging.cycles_per_rev": int(cog[0]["cycles_per_rev"]),
                           "effects.cogging.phase": float(cog[0]["phase"])})
        mbase = base.replace(merged) if merged else base
        fields = [f for f in VECTOR_FIELDS]
        together, alone = [], []
        for k, h in enumerate(self.flat):
            p = h.params
            ok = (set(p.effects) <= set(BATCH_EFFECTS) and set(p.effects) <= set(mbase.effects)
                  and p.model == mbase.model and p.sensor == mbase.sensor
                  and p.servo == mbase.servo)
            if ok and "cogging" in p.effects:
                ok = p.effects["cogging"]["cycles_per_rev"] == \
                    mbase.effects["cogging"]["cycles_per_rev"]
            if ok:
                vals = {}
                for f in fields:
                    if f.startswith("effects.") and f.split(".")[1] not in mbase.effects:
                        continue
                    try:
                        v = float(p.get(f)) if (not f.startswith("effects.") or
                                                f.split(".")[1] in p.effects) else \
                            float(mbase.get(f))
                    except (KeyError, AttributeError):
                        continue
                    vals[f] = v
                together.append((k, vals))
            else:
                alone.append(k)
        self._mbase, self._together, self._alone = mbase, together, alone

    def _simulate(self, cmds: np.ndarray):
        """Per hypothesis: outputs (M, n_out) weighted by 1/sigma, peaks; nuisance S on base.

        With ``problem.loop_noise_draws`` K > 0 the sensor noise is in the loop: the PD law
        tau = Kp (theta_c - theta - n_theta) - Kd (theta_dot + n_rate) is that of the command
        theta_c - n_theta - (Kd / Kp) n_rate, so each command is played K times with such a
        perturbation (fixed draws: common random numbers for every command) and the outputs
        and sensitivities are the means over the draws: the part of an effect's signature
        that a noise-free candidate can fit (a sticking decided by the noise averages out).
        """
        K = self.problem.loop_noise_draws
        if K <= 0:
            return self._simulate_clean(cmds)
        M, n = cmds.shape
        if not hasattr(self, "_loop_noise"):
            rng = np.random.default_rng(self.problem.seed + 7919)
            kp, kd = self.base.servo.kp, self.base.servo.kd
            e = -(rng.normal(0, self.noise["theta"], (K, n))
                  + kd / kp * rng.normal(0, self.rate_noise, (K, n)))
            e[:, 0] = 0.0
            self._loop_noise = e
        noisy = (cmds[None] + self._loop_noise[:, None]).reshape(K * M, n)
        Y, S, tau_pk, tip_pk = self._simulate_clean(noisy)
        Y = Y.reshape(Y.shape[0], K, M, -1).mean(axis=1)
        S = None if S is None else S.reshape(K, M, *S.shape[1:]).mean(axis=0)
        return Y, S, tau_pk.reshape(K, M).max(axis=0), tip_pk.reshape(K, M).max(axis=0)

    def _simulate_clean(self, cmds: np.ndarray):
        """_simulate without loop noise."""
        if not hasattr(self, "_mbase"):
            self._plan()
        M = cmds.shape[0]
        w = np.array([1.0 / self.noise[s] for s in SIGNALS])
        H = len(self.flat)
        outs = [None] * H
        tau_pk, tip_pk = np.zeros(M), np.zeros(M)

        def weighted(r):
            return np.concatenate([getattr(r, s) * w[i] for i, s in enumerate(SIGNALS)], axis=1)

        # one batch: every vectorisable hypothesis x command, then the nuisance perturbations
        groups = [vals for _, vals in self._together]
        names = [nm for nm in NUISANCE if float(self.base.get(nm)) > 0] \
            if self.problem.nuisance else []
        base_vals = groups[0] if self._together and self._together[0][0] == 0 else \
            {f: float(self.base.get(f)) for f in names}
        for k, nm in enumerate(names):
            g = dict(base_vals)
            g[nm] = g.get(nm, float(self.base.get(nm))) * 1.01
            groups.append(g)
        S = None
        if groups:
            keys = sorted({f for g in groups for f in g})
            values = {f: np.repeat([g.get(f, float(self._mbase.get(f))) for g in groups], M)
                      for f in keys}
            r = simulate_batch(self._mbase, np.tile(cmds, (len(groups), 1)),
                               self.problem.duration, values=values)
            self.evaluations += M * len(groups)
            y = weighted(r).reshape(len(groups), M, -1)
            tau = np.max(np.abs(r.tau), axis=1).reshape(len(groups), M)
            tip = np.max(np.abs(r.tip), axis=1).reshape(len(groups), M)
            for g, (k, _) in enumerate(self._together):
                outs[k] = y[g]
                tau_pk = np.maximum(tau_pk, tau[g])
                tip_pk = np.maximum(tip_pk, tip[g])
            nt = len(self._together)
        for k in self._alone:
            r = simulate_batch(self.flat[k].params, cmds, self.problem.duration)
            self.evaluations += M
            outs[k] = weighted(r)
            tau_pk = np.maximum(tau_pk, np.max(np.abs(r.tau), axis=1))
            tip_pk = np.maximum(tip_pk, np.max(np.abs(r.tip), axis=1))
        if names:
            if self._together and self._together[0][0] == 0:
                y0, Sy = outs[0], y[nt:]
            else:   # base not vectorisable with the rest: its own nuisance batch
                return np.stack(outs), self._sensitivities(cmds, outs[0], w), tau_pk, tip_pk
            S = np.transpose((Sy - y0[None]) / 0.01, (1, 2, 0))
        return np.stack(outs), S, tau_pk, tip_pk

    def _sensitivities(self, cmds, y0, w):
        """(M, n_out, P) weighted output sensitivities to the nuisance parameters (relative
        steps of 1 %), by one batch on the base model."""
        M = cmds.shape[0]
        names = [nm for nm in NUISANCE if float(self.base.get(nm)) > 0]
        vals = {}
        base_vals = {nm: float(self.base.get(nm)) for nm in names}
        P = len(names)
        for k, nm in enumerate(names):
            v = np.full(M * P, base_vals[nm])
            v[k * M:(k + 1) * M] *= 1.01
            vals[nm] = v
        r = simulate_batch(self.base, np.tile(cmds, (P, 1)), self.problem.duration, values=vals)
        self.evaluations += M * P
        y = np.concatenate([getattr(r, s) * w[i] for i, s in enumerate(SIGNALS)], axis=1)
        S = (y.reshape(P, M, -1) - y0[None]) / 0.01
        return np.transpose(S, (1, 2, 0))

    def _prior_outputs(self):
        """(Y (H, n_prior_out), S (n_prior_out, P) or None) of the prior commands, stacked."""
        if self._prior_out is None:
            Y, S, _, _ = self._simulate(np.stack(self.prior))
            H, Mp = Y.shape[0], Y.shape[1]
            self._prior_out = (Y.reshape(H, -1),
                               None if S is None else S.reshape(Mp * S.shape[1], -1))
        return self._prior_out

    def prior_distances(self) -> np.ndarray:
        """(pairs,) D_ij of the prior recordings alone (nuisance refitted on them)."""
        if not self.prior:
            return np.zeros(len(self.pairs))
        Yp, Sp = self._prior_outputs()
        if self._conditional:   # a pair against a reference model: as the criterion sees it
            return self._detection(Yp[:, None, :], None if Sp is None else Sp[None],
                                   joint=False)[1][0]
        return self._distances(Yp[:, None, :], None if Sp is None else Sp[None], joint=False)[0]

    def _distances(self, Y, S, joint: bool = True) -> np.ndarray:
        """(M, pairs) D_ij, after projecting out span(S) when given; with prior commands
        (``joint``) each command's outputs are stacked under theirs and projected together."""
        M = Y.shape[1]
        D = np.empty((M, len(self.pairs)))
        if joint and self.prior:
            Yp, Sp = self._prior_outputs()
            Y = np.concatenate([np.repeat(Yp[:, None, :], M, axis=1), Y], axis=2)
            if S is not None and Sp is not None:
                S = np.concatenate([np.repeat(Sp[None], M, axis=0), S], axis=1)
            else:
                S = None
        Q = None
        if S is not None:
            Q = [np.linalg.qr(S[m])[0] for m in range(M)]
        for p, members in enumerate(self._flat_pairs):
            acc = np.zeros(M)
            for i, j in members:
                d = Y[i] - Y[j]
                if Q is not None:
                    d = np.stack([d[m] - Q[m] @ (Q[m].T @ d[m]) for m in range(M)])
                acc += np.sum(d * d, axis=1)
            D[:, p] = acc / len(members)
        return D

    def _detection(self, Y, S, joint: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Expected detection (M,), D per pair (M, pairs), detection probability per pair.

        Each effect member k (a shape or a magnitude of the prior; its family f) is accepted
        with probability P_k = Phi((D_k - L) / (2 sqrt(D_k))), D_k its joint distance to the
        base, L = ``detection_level``: the finder's statistic is D_k + 2 sqrt(D_k) z with z
        standard normal (the noise's projection on the difference). The criterion is the
        mean over families of the mean P over their members: the expected share of the
        effects the recordings let the finder name (a Bayesian design over the magnitude
        and shape prior the members stand for). A hypothesis with a reference model
        (:func:`~flexlink_ros.experiment.hypotheses.conditional_hypotheses`) has D_k against
        that reference, with the reference's refitted fields projected out beside the
        nuisance (finite-difference sensitivities, relative step REFIT_STEP).
        """
        from scipy.special import ndtr
        M = Y.shape[1]
        if joint and self.prior:
            Yp, Sp = self._prior_outputs()
            Y = np.concatenate([np.repeat(Yp[:, None, :], M, axis=1), Y], axis=2)
            S = None if S is None or Sp is None else \
                np.concatenate([np.repeat(Sp[None], M, axis=0), S], axis=1)
        Q = None if S is None else [np.linalg.qr(S[m])[0] for m in range(M)]
        D = np.zeros((M, len(self.pairs)))
        P = np.zeros((M, len(self.pairs)))
        L = self.detection_level
        for p, members in enumerate(self._flat_pairs):
            base_members = sorted({i for i, _ in members})
            i0 = base_members[0]
            Qp, Lp = Q, L * self.hyps[self.pairs[p][1]].level_factor
            if p in self._conditional:   # against the reference, its fields refitted too
                i0, perturbed = self._conditional[p]
                if perturbed:
                    extra = np.stack([(Y[k] - Y[i0]) / st for k, st in perturbed], axis=-1)
                    Sp = extra if S is None else np.concatenate([S, extra], axis=2)
                    Qp = [np.linalg.qr(Sp[m])[0] for m in range(M)]
            ks = sorted({j for _, j in members})
            for j in ks:
                d = Y[j] - Y[i0]
                if Qp is not None:
                    d = np.stack([d[m] - Qp[m] @ (Qp[m].T @ d[m]) for m in range(M)])
                Dk = np.sum(d * d, axis=1)
                D[:, p] += Dk / len(ks)
                P[:, p] += ndtr((Dk - Lp) / (2 * np.sqrt(np.maximum(Dk, 1e-12)))) / len(ks)
        return P.mean(axis=1), D, P

    def _softmin(self, D: np.ndarray) -> np.ndarray:
        T = self.problem.softmin
        L = np.log(np.maximum(D, 1e-12))
        lo = L.min(axis=1, keepdims=True)
        return lo[:, 0] - T * np.log(np.mean(np.exp(-(L - lo) / T), axis=1))

    def _command_rate(self, cmds: np.ndarray) -> np.ndarray:
        """(M,) peak command rate of each command, rad/s: of theta_c_dot (central
        differences, as the design file writes it) and of the change between samples (what
        the player also checks, loop.cores.check_trajectory)."""
        central = np.abs(np.gradient(cmds, 1.0 / self.rate, axis=-1))
        forward = np.abs(np.diff(cmds, axis=-1)) * self.rate
        return np.maximum(np.max(central, axis=-1), np.max(forward, axis=-1))

    def _violation(self, cmds, tau_pk, tip_pk) -> np.ndarray:
        th = np.max(np.abs(cmds), axis=1)
        v = (np.maximum(tau_pk / self.torque_limit - 1, 0) ** 2
             + np.maximum(tip_pk / self.tip_limit - 1, 0) ** 2
             + np.maximum(th / self.problem.travel - 1, 0) ** 2
             + np.maximum(self._command_rate(cmds) / self.problem.command_rate_limit - 1, 0)
             ** 2)
        return v

    def _information(self, cmds: np.ndarray):
        """D-optimal: log det F (M,), F (M, P, P), peaks, of the base model.

        F = J^T J with J the noise-weighted output sensitivities to the logarithm of each
        parameter of ``problem.parameters`` (1 % steps; a parameter at 0 steps by 1 % of its
        typical size and its sensitivity is per that size), after projecting out the
        sensitivities of the nuisance parameters the fit also frees (Ds-optimality: the
        information left once the other free parameters are refitted). F^-1 is then the
        Cramer-Rao bound of the relative parameter errors under the sensor noise.
        """
        from ..identification.grey_box import TYPICAL_SCALE
        M = cmds.shape[0]
        wanted = list(self.problem.parameters)
        others = [nm for nm in NUISANCE if nm not in wanted and float(self.base.get(nm)) > 0] \
            if self.problem.nuisance else []
        names = wanted + others
        v0 = {nm: float(self.base.get(nm)) for nm in names}
        G = len(names) + 1
        values = {nm: np.repeat([v0[nm] + (0.01 * (abs(v0[nm]) or TYPICAL_SCALE.get(nm, 1.0))
                                           if g == k + 1 else 0.0) for g in range(G)], M)
                  for k, nm in enumerate(names)}
        r = simulate_batch(self.base, np.tile(cmds, (G, 1)), self.problem.duration,
                           values=values)
        self.evaluations += M * G
        w = [1.0 / self.noise[s] for s in SIGNALS]
        y = np.concatenate([getattr(r, s) * w[i] for i, s in enumerate(SIGNALS)],
                           axis=1).reshape(G, M, -1)
        J = np.transpose((y[1:] - y[0][None]) / 0.01, (1, 2, 0))   # (M, n_out, P)
        Pa = len(wanted)
        F = np.empty((M, Pa, Pa))
        for m in range(M):
            Ja = J[m, :, :Pa]
            if len(others):
                Q = np.linalg.qr(J[m, :, Pa:])[0]
                Ja = Ja - Q @ (Q.T @ Ja)
            F[m] = Ja.T @ Ja
        ev = np.linalg.eigvalsh(F)
        logdet = np.sum(np.log(np.maximum(ev, 1e-12)), axis=1)
        tau_pk = np.max(np.abs(r.tau[:M]), axis=1)
        tip_pk = np.max(np.abs(r.tip[:M]), axis=1)
        return logdet, F, tau_pk, tip_pk

    def evaluate(self, cmds: np.ndarray):
        """Criterion (M,), penalised objective (M,), D (M, pairs) or F (M, P, P) when
        d-optimal, peaks of each command."""
        cmds = np.atleast_2d(np.asarray(cmds, dtype=float))
        if self.d_optimal:
            crit, D, tau_pk, tip_pk = self._information(cmds)
        else:
            Y, S, tau_pk, tip_pk = self._simulate(cmds)
            if self.detection:
                crit, D, self._last_p = self._detection(Y, S)
            else:
                D = self._distances(Y, S)
                crit = self._softmin(D)
        obj = -crit + self.problem.penalty * self._violation(cmds, tau_pk, tip_pk)
        return crit, obj, D, tau_pk, tip_pk

    def score(self, name: str, cmd: np.ndarray) -> CommandScore:
        cmd = _fit_length(np.asarray(cmd, dtype=float), self.n + 1)
        crit, _, D, tau, tip = self.evaluate(cmd[None])
        th = float(np.max(np.abs(cmd)))
        tol = 1e-9
        feasible = bool(tau[0] <= self.torque_limit * (1 + tol)
                        and tip[0] <= self.tip_limit * (1 + tol)
                        and th <= self.problem.travel * (1 + tol)
                        and self._command_rate(cmd[None])[0]
                        <= self.problem.command_rate_limit * (1 + tol))
        if self.d_optimal:
            F = D[0]
            ev = np.linalg.eigvalsh(F)
            try:
                var = np.diag(np.linalg.inv(F)) if ev[0] > 1e-12 else np.full(len(F), np.inf)
            except np.linalg.LinAlgError:
                var = np.full(len(F), np.inf)
            se = {nm: float(math.sqrt(v)) if v >= 0 else math.inf
                  for nm, v in zip(self.problem.parameters, var)}
            worst = max(se, key=se.get)
            return CommandScore(name, float(crit[0]), float(ev[0]), (worst, ""), {},
                                float(tau[0]), float(tip[0]), th, feasible, stderr=se)
        d = D[0]
        # the worst pair: the least detectable effect (detection), else the closest pair
        k = int(np.argmin(self._last_p[0])) if self.detection else int(np.argmin(d))
        i, j = self.pairs[k]
        names = [h.name for h in self.hyps]
        sc = CommandScore(name, float(crit[0]), float(d[k]), (names[i], names[j]),
                          {f"{names[a]}|{names[b]}": float(d[p])
                           for p, (a, b) in enumerate(self.pairs)},
                          float(tau[0]), float(tip[0]), th, feasible)
        if self.detection:
            sc.detection = {names[b]: float(self._last_p[0][p])
                            for p, (_, b) in enumerate(self.pairs)}
        return sc

    def feasible_scale(self, make, lo: float = 0.0, hi: float = 1.0, iters: int = 7) -> float:
        """Largest factor s in (lo, hi] (bisection) with make(s) meeting every constraint."""
        def ok(s):
            try:
                return self.score("trial", make(s)).feasible
            except SimulationError:
                return False
        if ok(hi):
            return hi
        for _ in range(iters):
            mid = 0.5 * (lo + hi)
            if ok(mid):
                lo = mid
            else:
                hi = mid
        return lo


def _fit_length(cmd: np.ndarray, n: int) -> np.ndarray:
    if cmd.size >= n:
        return cmd[:n]
    return np.concatenate([cmd, np.full(n - cmd.size, cmd[-1])])


def design_experiment(hypotheses: list[Hypothesis], noise: dict[str, float] | None = None,
                      problem: ExperimentProblem | None = None,
                      slew: np.ndarray | None = None,
                      prior: list[np.ndarray] | None = None) -> ExperimentResult:
    """Design the command that maximises the soft-min discrimination (module docstring).

    Parameters
    ----------
    hypotheses : list of Hypothesis
        The first is the base model (its parameters give the nuisance sensitivities).
    noise : dict, optional
        Sensor noise (1 sigma) of 'theta' (rad) and 'tip' (m); default :data:`DEFAULT_NOISE`.
    problem : ExperimentProblem, optional
    slew : array, optional
        Samples of the 2 s optimized slew, compared among the standard manoeuvres.
    prior : list of arrays, optional
        Commands of the recordings already made (e.g. the standard three), at the servo rate;
        fitted to the design's duration (held or cut). Every score is then that of the prior
        recordings together with the command (D of all of them, the nuisance refitted on all),
        so the design aims at what they leave undecided. The d-optimal criterion ignores it.

    Returns
    -------
    ExperimentResult (the comparisons: the standard manoeuvres, a PRBS and a chirp of the same
    duration, the PRBS and chirp amplitudes the largest within the same constraints).
    """
    problem = problem or ExperimentProblem()
    start = time.perf_counter()
    des = ExperimentDesign(hypotheses, noise or {}, problem,
                           prior=None if problem.criterion == "d-optimal" else prior)
    # the comparisons first: the best feasible one is the design's starting command
    comps = [des.score(name, c) for name, c in
             standard_commands(problem.duration, des.rate, slew).items()]
    amp = problem.travel
    a_prbs = amp * des.feasible_scale(
        lambda s: prbs(s * amp, problem.duration, des.rate, problem.seed))
    a_chirp = amp * des.feasible_scale(lambda s: chirp(s * amp, problem.duration, des.rate))
    extra_cmds = {"prbs": prbs(a_prbs, problem.duration, des.rate, problem.seed),
                  "chirp": chirp(a_chirp, problem.duration, des.rate)}
    comps += [des.score(name, c) for name, c in extra_cmds.items()]
    cmds = {**standard_commands(problem.duration, des.rate, slew), **extra_cmds}
    starts = list(comps)
    prim_scores = {}
    use_primitives = problem.primitives if problem.primitives is not None else \
        problem.criterion == "detection"
    if use_primitives:   # structured starts, each scaled into the limits
        def fit(c):
            return des.feasible_scale(lambda s: s * c)
        for name, c in primitive_commands(problem.duration, des.rate, problem.travel,
                                          fit=fit).items():
            sc = des.feasible_scale(lambda s, c=c: s * c)
            if sc <= 0:
                continue
            cmds[name] = sc * c
            starts.append(des.score(name, cmds[name]))
            prim_scores[name] = starts[-1].criterion
    feasible = [c for c in starts if c.feasible] or starts
    ranked = sorted(feasible, key=lambda c: c.criterion, reverse=True)
    big = 1e6
    h = problem.fd_step
    lo, hi = -problem.max_rate, problem.max_rate

    def descend(base_cmd):
        """Projected steepest descent on the correction rates from ``base_cmd``."""
        def command(u):
            return base_cmd + des.command(u)

        def objective(U):
            try:
                return des.evaluate(np.stack([command(u) for u in U]))[1]
            except SimulationError:
                return np.full(len(U), big)
        x = np.zeros(problem.intervals)
        f_x = float(objective(x[None])[0])
        iters = 0
        for _ in range(problem.max_iterations):
            # central differences, all 2N perturbed commands in one batch per hypothesis
            # group; their points are trial steps too (the criterion jumps where the hub
            # starts or stops sticking, so a difference quotient alone can point the wrong way)
            E = h * np.eye(x.size)
            pts = np.clip(np.vstack([x + E, x - E]), lo, hi)
            f = objective(pts)
            g = (f[:x.size] - f[x.size:]) / (2 * h)
            norm = float(np.linalg.norm(g))
            trials = [pts]
            if np.isfinite(norm) and norm > 0:
                trials.append(np.stack([np.clip(x - a * problem.max_rate * g / norm, lo, hi)
                                        for a in (1.0, 0.4, 0.15)]))
                f = np.concatenate([f, objective(trials[-1])])
            pts = np.vstack(trials)
            k = int(np.argmin(f))
            iters += 1
            if f[k] >= f_x:
                break
            x, f_x = pts[k], float(f[k])
        scale = des.feasible_scale(lambda s: s * command(x))
        theta_c = scale * command(x)
        return theta_c, scale * x, scale, des.score("designed", theta_c), iters

    # from each of the best ``starts`` feasible comparisons; the best feasible end wins
    runs = []
    for c in ranked[:max(1, problem.starts)]:
        base_cmd = _fit_length(cmds[c.name], des.n + 1)
        theta_c, u, scale, score, it = descend(base_cmd)
        if score.criterion < c.criterion and c.feasible:   # the search made it worse
            theta_c, u, scale = base_cmd.copy(), np.zeros(problem.intervals), 1.0
            score = des.score("designed", theta_c)
        runs.append((not score.feasible, -score.criterion, c.name, theta_c, u, scale, score, it))
    runs.sort(key=lambda r: (r[0], r[1]))
    _, _, start_name, theta_c, u, scale, score, _ = runs[0]
    iters = sum(r[7] for r in runs)
    t = np.arange(des.n + 1) / des.rate
    return ExperimentResult(t=t, theta_c=theta_c, u=u, score=score, comparisons=comps,
                            hypotheses=des.hyps, noise=des.noise,
                            torque_limit=des.torque_limit, tip_limit=des.tip_limit,
                            travel=problem.travel, duration=problem.duration, rate=des.rate,
                            iterations=iters, evaluations=des.evaluations, scale=scale,
                            design_time_s=time.perf_counter() - start,
                            extra={"prbs_amplitude_rad": a_prbs, "chirp_amplitude_rad": a_chirp,
                                   "start": start_name, "criterion_name": problem.criterion,
                                   "primitives": prim_scores,
                                   "detection_level": des.detection_level
                                   if des.detection else None,
                                   "starts": [r[2] for r in sorted(runs, key=lambda r: r[2])],
                                   "untestable": dict(des.untestable),
                                   "prior_recordings": len(des.prior),
                                   "prior_distances": {
                                       f"{des.hyps[i].name}|{des.hyps[j].name}": float(d)
                                       for (i, j), d in zip(des.pairs, des.prior_distances())}
                                   if des.prior else {},
                                   "parameters": list(problem.parameters)})


def undetected_level(prior_samples: int) -> float:
    """D (2 KL) below which the finder does not accept an effect on recordings of
    ``prior_samples`` output samples (hub angle and tip counted apart).

    The finder accepts an effect of k = 1 parameter when its delta BIC on the training half of
    the samples, -D_train + ln(n_train), is below -BIC_THRESHOLD (diagnosis.core), with
    D_train about D / 2: D > 2 (BIC_THRESHOLD + ln(n / 2)). About 34 for three 6 s recordings.
    """
    from ..diagnosis.core import BIC_THRESHOLD
    return 2.0 * (BIC_THRESHOLD + math.log(max(prior_samples / 2.0, 2.0)))


def undetected_hypotheses(hypotheses: list[Hypothesis], noise: dict[str, float] | None,
                          problem: ExperimentProblem, prior: list[np.ndarray],
                          level: float | None = None, iterations: int = 5
                          ) -> tuple[list[Hypothesis], dict[str, dict]]:
    """The hypotheses at the largest magnitudes the prior recordings leave undecided.

    Each effect hypothesis' magnitude (:func:`scaled_effect_values`) is scaled so that the
    prior recordings' D against the base model (nuisance refitted on them) is ``level``
    (default :func:`undetected_level`): the magnitude the finder would just not accept on
    them, the largest the data cannot yet rule out. Log-secant steps on log D against log
    scale (D grows about as scale^2 for a small effect), from the given magnitudes.

    Returns
    -------
    (hypotheses, info): the rescaled list (base first, as given) and {"level": D aimed at,
    "simulations": count, "hypotheses": {name: {"scale", "prior_distance", "values"}}}
    (hypotheses without one magnitude are kept as given and not listed).
    """
    if not prior:
        raise ExperimentError("undetected magnitudes need the prior recordings' commands")
    base = hypotheses[0]
    probe = ExperimentDesign(hypotheses[:2], noise or {}, problem)
    if problem.torque_limit is None:   # one default budget for every probe
        from dataclasses import replace
        problem = replace(problem, torque_limit=probe.torque_limit)
    n_out = len(prior) * (probe.n + 1) * len(SIGNALS)
    level = float(level if level is not None else undetected_level(n_out))
    out, rows, evals = [base], {}, 0

    def distance(h, sc):
        nonlocal evals
        hs, *alts = [_variant(base.params, h.effect,
                              scaled_effect_values(base.params, h.effect, m.values, sc))
                     for m in [h] + list(h.alternatives)]
        hs.alternatives = alts
        d = ExperimentDesign([base, hs], noise or {}, problem, prior=prior)
        D = float(d.prior_distances()[0])
        evals += d.evaluations
        return hs, D
    for h in hypotheses[1:]:
        if h.effect is None or scaled_effect_values(base.params, h.effect, h.values, 1.0) is None:
            out.append(h)
            continue
        sc, (hs, D) = 1.0, distance(h, 1.0)
        pts = [(sc, D)]
        for _ in range(iterations):
            if D > 0 and abs(math.log(D / level)) < 0.1:
                break
            if len(pts) >= 2 and pts[-1][1] > 0 and pts[-2][1] > 0 and pts[-1][0] != pts[-2][0]:
                (s0, d0), (s1, d1) = pts[-2], pts[-1]
                slope = (math.log(d1) - math.log(d0)) / (math.log(s1) - math.log(s0))
                slope = min(max(slope, 0.5), 4.0)
            else:
                slope = 2.0
            step_ = (math.log(level) - math.log(max(D, 1e-12))) / slope
            sc = float(sc * math.exp(min(max(step_, -3.0), 3.0)))
            hs, D = distance(h, sc)
            pts.append((sc, D))
        out.append(Hypothesis(h.name, hs.params, h.effect, hs.values, hs.alternatives))
        rows[h.name] = {"scale": sc, "prior_distance": D, "values": hs.values}
    return out, {"level": level, "simulations": evals, "hypotheses": rows}


#: Magnitude prior of :func:`magnitude_prior`: factors on the undecided magnitudes, spread
#: log-evenly over a factor of two (the width of the benchmark's bands; about where the data
#: stop deciding, below and above).
PRIOR_SCALES = (0.6, 0.85, 1.2)


def magnitude_prior(hypotheses: list[Hypothesis], scales: tuple[float, ...] = PRIOR_SCALES
                    ) -> list[Hypothesis]:
    """Each effect hypothesis as a family over a magnitude prior (a Bayesian design).

    Every member (shape) of an effect that has one magnitude (:func:`scaled_effect_values`)
    is repeated at each factor of ``scales`` on its magnitude; the design then scores the
    expectation over the members (the mean D, or the mean detection probability), not one
    point hypothesis. The base and effects without one magnitude are kept as given.
    """
    base = hypotheses[0]
    out = [base]
    for h in hypotheses[1:]:
        members = [h] + list(h.alternatives)
        if h.effect is None or scaled_effect_values(base.params, h.effect, h.values, 1.0) is None:
            out.append(h)
            continue
        fam = [_variant(base.params, h.effect,
                        scaled_effect_values(base.params, h.effect, m.values, sc))
               for sc in scales for m in members]
        first, *alts = fam
        out.append(Hypothesis(h.name, first.params, h.effect, first.values, alts))
    return out
