"""Every design and baseline played on the same plant: the table and curves of the README."""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import OptimizationError
from ..params import Params
from .baselines import baseline
from .insensitivity import (GRID_COULOMB, GRID_FREQUENCY, GRID_TIP_MASS, InsensitivityCurve,
                            RobustnessGrid, insensitivity_curve, robustness_grid)
from .problem import SlewProblem
from .results import DesignResult
from .solver import optimize

DEFAULT_ROWS = ("step", "min_jerk", "zv", "zvd", "ei", "ei2", "si", "second_order",
                "high_fidelity")
# the robust high-fidelity design (any robust_* range > 0): added after the rows, labelled so
# (its DesignResult.model is this label; the optimized rows use the problem without it)
ROBUST_ROW = "high_fidelity_robust"


@dataclass
class Comparison:
    """Designs (in row order) with their insensitivity curves."""

    params_source: str
    problem: SlewProblem
    designs: list[DesignResult]
    curves: dict[str, InsensitivityCurve] = field(default_factory=dict)
    grids: dict[str, RobustnessGrid] = field(default_factory=dict)
    wall_time_s: float = 0.0
    stiction_band_rad: float = 0.0   # breakaway / Kp: where a stuck hub may rest

    def table(self) -> list[dict]:
        """One flat row per design (SI units and degrees where a human reads them)."""
        rows = []
        for d in self.designs:
            m = d.playback
            row = {"design": d.model, "tf_s": d.tf, "solve_time_s": d.solve_time_s,
                   "iterations": d.iterations,
                   "final_error_deg": math.degrees(m.final_error_rad),
                   "overshoot_deg": math.degrees(m.overshoot_rad),
                   "peak_torque_nm": m.peak_torque_nm, "peak_tip_mm": 1000 * m.peak_tip_m,
                   "residual_tip_mm": 1000 * m.residual_tip_max_m,
                   "residual_hub_deg": math.degrees(m.residual_hub_max_rad),
                   "settle_time_s": m.settle_time_s, "stick_slip_events": m.stick_slip_events}
            c = self.curves.get(d.model)
            if c is not None:
                row["worst_residual_tip_mm_pm30"] = 1000 * float(np.max(c.residual_tip_max_m))
                lo, hi = c.band(1e-3)
                row["tip_below_1mm_band"] = [lo, hi]
            g = self.grids.get(d.model)
            if g is not None:
                w = g.worst()
                row.update({"worst_residual_tip_mm_frequency_line":
                            1000 * w["frequency_line_tip_m"],
                            "worst_final_error_deg_frequency_line":
                                math.degrees(w["frequency_line_error_rad"]),
                            "worst_residual_tip_mm_grid": 1000 * w["grid_tip_m"],
                            "worst_final_error_deg_grid": math.degrees(w["grid_error_rad"])})
            rows.append(row)
        return rows

    def markdown(self) -> str:
        """The table as GitHub markdown, then residual tip vs frequency error (if computed).

        A point the plant could not play (the one-mode model's tip bound) shows as
        "out of range", never as nan.
        """
        errs = [c.errors for c in self.curves.values()]
        span = (f"freq. {_percent(errs[0][0])}..{_percent(errs[0][-1])}" if errs
                else "freq. errors")
        head = ("| design | move time s | final error deg | overshoot deg | peak torque N m | "
                f"peak tip mm | residual tip mm | residual hub deg | worst residual tip mm, "
                f"{span} | design time ms |")
        lines = [head, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in self.table():
            worst = r.get("worst_residual_tip_mm_pm30")
            lines.append(f"| {r['design']} | {r['tf_s']:.2f} | {r['final_error_deg']:+.3f} | "
                         f"{r['overshoot_deg']:.3f} | {r['peak_torque_nm']:.3f} | "
                         f"{r['peak_tip_mm']:.2f} | {r['residual_tip_mm']:.3f} | "
                         f"{r['residual_hub_deg']:.3f} | {_mm_cell(worst)} | "
                         f"{1000 * r['solve_time_s']:.1f} |")
        if errs and all(np.array_equal(e, errs[0]) for e in errs):
            lines += ["", "| residual tip mm at flexible-frequency error | "
                      + " | ".join(_percent(e) for e in errs[0]) + " |",
                      "|---|" + "---:|" * len(errs[0])]
            for d in self.designs:
                c = self.curves.get(d.model)
                if c is not None:
                    lines.append(f"| {d.model} | " + " | ".join(
                        _mm_cell(1000 * x) for x in c.residual_tip_max_m) + " |")
        if self.grids:
            lines += ["", self.grid_markdown()]
        return "\n".join(lines)

    def grid_markdown(self) -> str:
        """Worst residual tip and final error of every design over the grid of plants."""
        g0 = next(iter(self.grids.values()))
        fe, ce, me = g0.frequency_errors, g0.coulomb_errors, g0.tip_mass_errors
        span = (f"freq. {100 * fe[0]:+.0f}..{100 * fe[-1]:+.0f} % ({fe.size} plants)")
        grid = (f"x cd {', '.join(f'{100 * c:+.0f}' for c in ce)} % x Mt "
                f"{', '.join(f'{100 * m:+.0f}' for m in me)} % ({fe.size * ce.size * me.size} "
                "plants)")
        lines = [f"| design | peak torque N m | worst residual tip mm, {span} | worst final "
                 f"error deg, same | worst residual tip mm, {grid} | worst final error deg, "
                 "same | design time ms |", "|---|---:|---:|---:|---:|---:|---:|"]
        for r in self.table():
            if "worst_residual_tip_mm_grid" not in r:
                continue
            lines.append(f"| {r['design']} | {r['peak_torque_nm']:.3f} | "
                         f"{r['worst_residual_tip_mm_frequency_line']:.2f} | "
                         f"{r['worst_final_error_deg_frequency_line']:.3f} | "
                         f"{r['worst_residual_tip_mm_grid']:.2f} | "
                         f"{r['worst_final_error_deg_grid']:.3f} | "
                         f"{1000 * r['solve_time_s']:.1f} |")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        pr = self.problem
        return {"params": self.params_source, "target_rad": pr.target, "tf_s": pr.tf,
                "intervals": pr.intervals, "wall_time_s": self.wall_time_s,
                "stiction_band_rad": self.stiction_band_rad,
                "table": self.table(),
                "designs": [d.to_dict() for d in self.designs],
                "insensitivity": {k: c.to_dict() for k, c in self.curves.items()},
                "grid": {k: g.to_dict() for k, g in self.grids.items()}}


def _percent(e: float) -> str:
    """A relative error as '+10 %' ('0 %', never '-0 %')."""
    v = round(100 * float(e))
    return f"{v:+d} %" if v else "0 %"


def _mm_cell(x) -> str:
    return "out of range" if x is None or not math.isfinite(x) else f"{x:.2f}"


def compare(params: Params, problem: SlewProblem | None = None, rows=DEFAULT_ROWS, *,
            modes="both", base: str = "step", errors=None, window: float = 4.0,
            insensitivity: bool = True, grid: bool = False, grid_frequency=GRID_FREQUENCY,
            grid_coulomb=GRID_COULOMB, grid_tip_mass=GRID_TIP_MASS,
            progress=None) -> Comparison:
    """Design every row (baselines and both optimized designs) and play each on the plant.

    Parameters
    ----------
    rows : iterable of str
        Baseline kinds ('step', 'min_jerk', 'zv', 'zvd', 'ei', 'ei2', 'si') and optimized
        models ('second_order', 'high_fidelity'); the robust high-fidelity design
        ('high_fidelity_robust') is added when the problem has a robust range (the other
        optimized rows are then designed without it).
    errors : array-like, optional
        Flexible-frequency errors of the insensitivity curves (default -30 %..+30 %).
    grid : bool
        Also play every design on the product grid of plants ``grid_frequency`` x
        ``grid_coulomb`` x ``grid_tip_mass`` (relative errors; default -20..+20 % in 2.5 %
        steps x -+30 % x -+20 %) and report the worst residual tip and final error.
    progress : callable, optional
        Called with one line of text before each design and each curve.
    """
    problem = problem or SlewProblem()
    start = time.perf_counter()
    designs = []
    rows = tuple(rows)
    if problem.robust and ROBUST_ROW not in rows:
        rows = rows + (ROBUST_ROW,)
    plain = SlewProblem()
    standard = problem.with_(robust_frequency=0.0, robust_coulomb=0.0, robust_tip_mass=0.0,
                             robust_inertia=0.0, robust_weight=plain.robust_weight,
                             robust_torque_ratio=plain.robust_torque_ratio)
    say = progress or (lambda line: None)
    for i, kind in enumerate(rows):
        say(f"[{time.perf_counter() - start:5.1f} s] design {i + 1}/{len(rows)}: {kind}")
        if kind in ("second_order", "high_fidelity"):
            designs.append(optimize(params, standard, kind, window=window))
        elif kind == ROBUST_ROW:
            if not problem.robust:
                raise OptimizationError(f"row {ROBUST_ROW!r} needs a problem with a robust "
                                        "range (robust_frequency, robust_coulomb, ... > 0)")
            d = optimize(params, problem, "high_fidelity", window=window)
            designs.append(dataclasses.replace(d, model=ROBUST_ROW))
        else:
            designs.append(baseline(params, kind, problem.target, problem.tf, modes=modes,
                                    base=base, play=True, window=window))
    curves = {}
    if insensitivity:
        for i, d in enumerate(designs):
            say(f"[{time.perf_counter() - start:5.1f} s] insensitivity {i + 1}/{len(designs)}: "
                f"{d.model}")
            curves[d.model] = insensitivity_curve(params, d.theta_c, d.target, d.tf, errors,
                                                  window)
    grids = {}
    if grid:
        for d in designs:
            grids[d.model] = robustness_grid(params, d.theta_c, d.target, d.tf, grid_frequency,
                                             grid_coulomb, grid_tip_mass, window)
    from .. import effects as _effects
    breakaway = max([params.actuator.coulomb] + [   # a stiction or Stribeck static level
        params.effects[n][e.excess_of] for n, e in _effects.ALL.items()
        if e.excess_of and n in params.effects])
    return Comparison(params_source=params.source, problem=problem, designs=designs,
                      curves=curves, grids=grids, wall_time_s=time.perf_counter() - start,
                      stiction_band_rad=breakaway / params.servo.kp)
