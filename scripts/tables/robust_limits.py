"""What limits the robust 90 deg / 2 s slew over the whole grid of plants (docs/optimization.md).

    .venv/bin/python scripts/tables/robust_limits.py [--json FILE] [--skip-plant]

Two measurements on config/testbed.yaml, every number judged on the exact stick-slip plant
(flexlink_ros.simulation.simulate_batch):

1. Robust designs (flexlink_ros.optimization.optimize) with one uncertain quantity at a time,
   each pair, all three, and all three with more torque, more rate intervals or a longer move.
   Each is played on the part of the grid of docs/optimization.md its options cover (frequency
   -20..+20 % in 2.5 % steps, Coulomb level -30/0/+30 %, tip mass -20/0/+20 %; a quantity the
   design does not cover stays nominal). The design model's own worst sample (residual
   amplitude and hub error at tf on the sampled design models) says whether the miss is the
   design problem's optimum or the smooth design model's mismatch with the plant.
2. A plant-in-the-loop correction (``--skip-plant`` leaves it out): from a robust design,
   trust-region steps on the minimax of max(|tip| / 1.5 mm, |final error| / 0.1 deg) over 81
   stick-slip plants (frequency -20..+20 % in 5 % steps x the Coulomb and tip-mass levels; the
   9 at the nominal frequency for the Coulomb + tip-mass rows) at every tick of [tf, tf + 2 s],
   each step a linear programme of the linearisation (forward differences through
   simulate_batch), |tau| <= 1.3x (or 3x) the paper design's peak on the nominal plant as a
   linearised constraint. An experiment, not part of the package: it shows what the exact
   plant allows from these starts when the design model is taken out of the way.

Prints the markdown table of docs/optimization.md ("Why the whole-grid targets are missed").
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from flexlink_ros.jsonsafe import write_json  # noqa: E402
from flexlink_ros.optimization import SlewProblem, optimize  # noqa: E402
from flexlink_ros.optimization.insensitivity import (GRID_COULOMB, GRID_FREQUENCY,  # noqa: E402
                                                     GRID_TIP_MASS, robustness_grid)
from flexlink_ros.optimization.problem import rate_to_samples  # noqa: E402
from flexlink_ros.params import testbed_params  # noqa: E402
from flexlink_ros.simulation.batch import simulate_batch  # noqa: E402

TARGET = math.pi / 2
FULL = {"robust_frequency": 0.2, "robust_coulomb": 0.3, "robust_tip_mass": 0.2}
# (label, SlewProblem fields)
ROWS = (
    ("paper design", {}),
    ("Coulomb only", {"robust_coulomb": 0.3}),
    ("tip mass only", {"robust_tip_mass": 0.2}),
    ("frequency only", {"robust_frequency": 0.2}),
    ("frequency + Coulomb", {"robust_frequency": 0.2, "robust_coulomb": 0.3}),
    ("frequency + tip mass", {"robust_frequency": 0.2, "robust_tip_mass": 0.2}),
    ("Coulomb + tip mass", {"robust_coulomb": 0.3, "robust_tip_mass": 0.2}),
    ("Coulomb + tip mass, torque 3x", {"robust_coulomb": 0.3, "robust_tip_mass": 0.2,
                                       "robust_torque_ratio": 3.0}),
    ("all three", FULL),
    ("all three, torque 3x", {**FULL, "robust_torque_ratio": 3.0}),
    ("all three, 40 intervals", {**FULL, "intervals": 40}),
    ("all three, tf 2.5 s", {**FULL, "tf": 2.5}),
    ("all three, tf 3 s", {**FULL, "tf": 3.0}),
)


def covered_grid(kw: dict) -> dict:
    """The grid levels of the quantities the design covers (the others nominal)."""
    return {"frequency_errors": GRID_FREQUENCY if kw.get("robust_frequency") else (0.0,),
            "coulomb_errors": GRID_COULOMB if kw.get("robust_coulomb") else (0.0,),
            "tip_mass_errors": GRID_TIP_MASS if kw.get("robust_tip_mass") else (0.0,)}


def hub_reversals(params, theta_c, tf: float) -> list[float]:
    """Times (s) in (0, tf) at which the nominal plant's hub rate changes sign."""
    res = simulate_batch(params, theta_c, tf)
    sign = np.sign(np.round(res.theta_dot[0], 6))
    moving = np.flatnonzero(sign != 0)
    out = []
    for a, b in zip(moving[:-1], moving[1:]):
        if sign[a] != sign[b] and 0 < res.t[b] < tf - 1e-9:
            out.append(float(res.t[b]))
    return out


def design_rows(params, paper_peak: float) -> list[dict]:
    rows = []
    for label, kw in ROWS:
        start = time.perf_counter()
        d = optimize(params, SlewProblem(**kw))
        wall = time.perf_counter() - start
        grid = covered_grid(kw)
        g = robustness_grid(params, d.theta_c, d.target, d.tf, **grid)
        w = g.worst()
        rob = d.info.get("robust")
        rows.append({
            "label": label, "options": kw, "design_s": wall,
            "torque_ratio": d.playback.peak_torque_nm / paper_peak,
            "grid_plants": int(g.residual_tip_max_m.size),
            "grid_tip_mm": 1000 * w["grid_tip_m"],
            "grid_error_deg": math.degrees(w["grid_error_rad"]),
            "design_model_worst_tip_mm": (1000 * max(rob["design_residual_tip_m"])
                                          if rob else None),
            "design_model_worst_error_deg": (math.degrees(max(map(abs,
                                                                  rob["design_hub_error_rad"])))
                                             if rob else None),
            "hub_reversals_s": hub_reversals(params, d.theta_c, d.tf),
            "u": d.u})
        print(f"  {label}: {rows[-1]['grid_tip_mm']:.2f} mm, "
              f"{rows[-1]['grid_error_deg']:.3f} deg ({wall:.1f} s)", file=sys.stderr)
    return rows


class PlantMinimax:
    """min over u of max over plants j and ticks k of |tip_jk| / tip_scale, |error_j| / error_scale.

    tip_jk: the tip at every servo tick of [tf, tf + window] (the residual-tip figure of the
    grid is their maximum), error_j: target - theta at tf + window; both on the stick-slip
    plant. Each step is the linear programme of the linearisation (forward differences through
    simulate_batch) in a box that grows and shrinks with the ratio of actual to predicted
    decrease. u keeps theta_c(tf) = target (steps in the null space of sum(u) h); |tau| <= the
    bound on the nominal plant, linearised.
    """

    def __init__(self, params, problem: SlewProblem, plants: dict, nominal: int,
                 tip_scale: float, error_scale: float, torque_bound: float,
                 window: float = 2.0):
        self.params, self.pr, self.plants = params, problem, plants
        self.nominal, self.window = nominal, window
        self.tip_scale, self.error_scale, self.bound = tip_scale, error_scale, torque_bound
        rate = params.servo.rate
        self.S = rate_to_samples(problem.tf, problem.intervals, rate)
        self.n_tf = problem.ticks(rate)
        N = problem.intervals
        self.Z = np.linalg.qr(np.vstack([np.ones(N), np.eye(N)[:-1]]).T)[0][:, 1:]
        self.P = len(next(iter(plants.values())))

    def run(self, U: np.ndarray):
        """Scaled figures (K, P * m + P) and nominal-plant torques (K, n) of K commands."""
        K = U.shape[0]
        cmd = np.repeat(U @ self.S.T, self.P, axis=0)
        values = {k: np.tile(v, K) for k, v in self.plants.items()}
        r = simulate_batch(self.params, cmd, self.pr.tf + self.window, values=values)
        tip = r.tip[:, self.n_tf:].reshape(K, -1) / self.tip_scale
        err = (self.pr.target - r.theta[:, -1]).reshape(K, self.P) / self.error_scale
        tau = r.tau.reshape(K, self.P, -1)[:, self.nominal, :self.n_tf]
        return np.concatenate([tip, err], axis=1), tau

    def solve(self, u0: np.ndarray, iterations: int = 30, step: float = 1e-4):
        u, radius = np.asarray(u0, float).copy(), 0.2
        history = []
        for _ in range(iterations):
            y, tau = self.run(np.vstack([u] + [u + step * z for z in self.Z.T]))
            Jy, Jt = (y[1:] - y[0]).T / step, (tau[1:] - tau[0]).T / step
            s0 = float(np.max(np.abs(y[0])))
            history.append(s0)
            while radius > 1e-5:
                dx, predicted = self._step(y[0], tau[0], Jy, Jt, radius)
                if dx is None:
                    radius /= 3
                    continue
                un = u + self.Z @ dx
                yn, tau_n = self.run(un[None])
                sn = float(np.max(np.abs(yn)))
                if sn < s0 and np.max(np.abs(tau_n)) <= self.bound * (1 + 1e-3):
                    gain = (s0 - sn) / max(s0 - predicted, 1e-12)
                    u, radius = un, (min(2 * radius, 1.0) if gain > 0.5 else radius)
                    break
                radius /= 3
            if radius <= 1e-5:
                break
        history.append(float(np.max(np.abs(self.run(u[None])[0]))))
        return u, history

    def _step(self, y0, tau0, Jy, Jt, radius):
        """min t s.t. |y0 + Jy dx| <= t, |tau0 + Jt dx| <= bound, |dx| <= radius (an LP)."""
        n, m, nt = Jy.shape[1], y0.size, tau0.size
        A = np.vstack([np.hstack([Jy, -np.ones((m, 1))]), np.hstack([-Jy, -np.ones((m, 1))]),
                       np.hstack([Jt, np.zeros((nt, 1))]), np.hstack([-Jt, np.zeros((nt, 1))])])
        b = np.concatenate([-y0, y0, self.bound - tau0, self.bound + tau0])
        res = linprog(np.r_[np.zeros(n), 1.0], A_ub=A, b_ub=b,
                      bounds=[(-radius, radius)] * n + [(0, None)], method="highs")
        return (res.x[:-1], float(res.x[-1])) if res.status == 0 else (None, None)


def plant_rows(params, rows: list[dict], paper_peak: float) -> list[dict]:
    ce, me = np.array(GRID_COULOMB), np.array(GRID_TIP_MASS)
    full_line, nominal_line = np.linspace(-0.2, 0.2, 9), np.array([0.0])
    inf, err = math.inf, math.radians(0.1)
    out = []
    # (label, start row, tf, frequency levels, final-error scale, torque ratio)
    for label, start, tf, fe, error_scale, ratio in (
            ("plant minimax, residual only", "all three", 2.0, full_line, inf, 1.3),
            ("plant minimax, residual and final error", "all three", 2.0, full_line, err, 1.3),
            ("plant minimax, residual and final error, torque 3x", "all three, torque 3x", 2.0,
             full_line, err, 3.0),
            ("plant minimax, residual and final error, tf 2.5 s", "all three, tf 2.5 s", 2.5,
             full_line, err, 1.3),
            ("plant minimax, Coulomb + tip mass", "Coulomb + tip mass", 2.0, nominal_line, err,
             1.3),
            ("plant minimax, Coulomb + tip mass, torque 3x", "Coulomb + tip mass, torque 3x",
             2.0, nominal_line, err, 3.0)):
        C, M, F = (a.ravel() for a in np.meshgrid(ce, me, fe, indexing="ij"))
        plants = {"link.stiffness_scale": params.link.stiffness_scale * (1 + F) ** 2,
                  "actuator.coulomb": params.actuator.coulomb * (1 + C),
                  "link.tip_mass": params.link.tip_mass * (1 + M)}
        nominal = int(np.flatnonzero((C == 0) & (M == 0) & (F == 0))[0])
        u0 = next(r["u"] for r in rows if r["label"] == start)
        pr = SlewProblem(tf=tf)
        mm = PlantMinimax(params, pr, plants, nominal, 1.5e-3, error_scale, ratio * paper_peak)
        t0 = time.perf_counter()
        u, history = mm.solve(u0)
        wall = time.perf_counter() - t0
        theta_c = mm.S @ u
        g = robustness_grid(params, theta_c, TARGET, tf,
                            frequency_errors=GRID_FREQUENCY if fe.size > 1 else (0.0,))
        w = g.worst()
        peak = float(np.max(np.abs(simulate_batch(params, theta_c, tf + 4.0).tau)))
        out.append({"label": label, "options": {"start": start, "plants": C.size,
                                                "torque_bound": ratio},
                    "design_s": wall, "torque_ratio": peak / paper_peak,
                    "grid_plants": int(g.residual_tip_max_m.size),
                    "grid_tip_mm": 1000 * w["grid_tip_m"],
                    "grid_error_deg": math.degrees(w["grid_error_rad"]),
                    "minimax_history": history, "u": u,
                    "hub_reversals_s": hub_reversals(params, theta_c, tf)})
        print(f"  {label}: score {history[0]:.2f} -> {history[-1]:.2f}; grid "
              f"{out[-1]['grid_tip_mm']:.2f} mm, {out[-1]['grid_error_deg']:.3f} deg "
              f"({wall:.1f} s)", file=sys.stderr)
    return out


def checks(params, rows: list[dict]) -> dict:
    """The figures the text around the table quotes (docs/optimization.md)."""
    from flexlink_ros.optimization.robust import Uncertainty

    out = {}
    n = SlewProblem().ticks(params.servo.rate)
    S = rate_to_samples(2.0, 20, params.servo.rate)
    coulomb = params.actuator.coulomb * (1 + np.array(GRID_COULOMB))
    for label, key in (("paper design", "paper"), ("Coulomb only", "coulomb_only")):
        theta_c = S @ next(r["u"] for r in rows if r["label"] == label)
        for name, scale in (("nominal", 1.0), ("softer_10pct", 0.9 ** 2)):
            res = simulate_batch(params, theta_c, 6.0, values={
                "actuator.coulomb": coulomb,
                "link.stiffness_scale": np.full(3, params.link.stiffness_scale * scale)})
            out[f"{key}_final_error_deg_cd_-30_0_30_{name}"] = \
                np.degrees(TARGET - res.theta[:, -1]).tolist()
        if key == "coulomb_only":
            res = simulate_batch(params, theta_c, 2.0)
            k = int(np.argmin(res.theta[0]))
            out["coulomb_only_hub_minimum_deg"] = math.degrees(res.theta[0, k])
            out["coulomb_only_hub_minimum_t_s"] = float(res.t[k])
    # the all-three design: design-model amplitude at tf vs the plant's max |tip| after tf
    d = optimize(params, SlewProblem(**FULL), play=False)
    rob = d.info["robust"]
    ps = [Uncertainty.apply(params, e) for e in rob["samples"]]
    res = simulate_batch(params, d.theta_c, 6.0, values={
        "link.stiffness_scale": np.array([p.link.stiffness_scale for p in ps]),
        "actuator.coulomb": np.array([p.actuator.coulomb for p in ps]),
        "link.tip_mass": np.array([p.link.tip_mass for p in ps])})
    plant = np.max(np.abs(res.tip[:, n:]), axis=1)
    model = np.array(rob["design_residual_tip_m"])
    line = np.array([set(e) == {"frequency"} for e in rob["samples"]])
    ratio = plant / model
    out["all_three_plant_over_design_model_frequency_line"] = [float(ratio[line].min()),
                                                               float(ratio[line].max())]
    out["all_three_plant_over_design_model_corners"] = [float(ratio[~line].min()),
                                                        float(ratio[~line].max())]
    return out


def markdown(rows: list[dict]) -> str:
    out = ["| design | options | plants | peak torque / paper's | worst residual tip mm | "
           "worst final error deg | design model's worst sample: tip mm / error deg | "
           "hub reverses at s |",
           "|---|---|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        opts = ", ".join(f"{k.replace('robust_', '')} {v:g}" if isinstance(v, float) else
                         f"{k.replace('robust_', '')} {v}" for k, v in r["options"].items())
        dm = ("" if r.get("design_model_worst_tip_mm") is None else
              f"{r['design_model_worst_tip_mm']:.2f} / {r['design_model_worst_error_deg']:.3f}")
        if "minimax_history" in r:
            h = r["minimax_history"]
            dm = f"minimax {h[0]:.2f} -> {h[-1]:.2f} (1 = on target)"
        rev = ", ".join(f"{t:.2f}" for t in r["hub_reversals_s"]) or "never"
        out.append(f"| {r['label']} | {opts or '(paper)'} | {r['grid_plants']} | "
                   f"{r['torque_ratio']:.2f} | {r['grid_tip_mm']:.2f} | "
                   f"{r['grid_error_deg']:.3f} | {dm} | {rev} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="also write every number as JSON")
    ap.add_argument("--skip-plant", action="store_true",
                    help="leave out the plant-in-the-loop experiment (a few minutes)")
    args = ap.parse_args(argv)
    params = testbed_params()
    paper = optimize(params, SlewProblem())
    paper_peak = paper.playback.peak_torque_nm
    rows = design_rows(params, paper_peak)
    if not args.skip_plant:
        rows += plant_rows(params, rows, paper_peak)
    quoted = checks(params, rows)
    print(markdown(rows))
    print()
    for k, v in quoted.items():
        print(f"{k}: {np.round(v, 3).tolist()}")
    if args.json:
        write_json(args.json, {"paper_peak_torque_nm": paper_peak, "rows": rows,
                               "checks": quoted})
    return 0


if __name__ == "__main__":
    sys.exit(main())
