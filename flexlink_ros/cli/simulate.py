"""flexlink simulate: play a command on the offline testbed and print its figures."""
from __future__ import annotations

import math

from ._common import add_params_argument, params_from_args, write_json


def register(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a command on the offline testbed",
                       description="Play a step or a minimum-jerk move through the 50 Hz PD servo "
                       "and the stick-slip plant; print final error, overshoot, peak tip "
                       "deflection, stick-slip events and wall time.")
    add_params_argument(p)
    p.add_argument("--command", choices=("step", "min_jerk"), default="step",
                   help="step, or a minimum-jerk move of --tf seconds (default %(default)s)")
    p.add_argument("--target-deg", type=float, default=90.0,
                   help="target angle, deg, within +-180 (default %(default)g)")
    p.add_argument("--tf", type=float, default=2.0,
                   help="move time of min_jerk, s, at most --duration (default %(default)g)")
    p.add_argument("--duration", type=float, default=6.0,
                   help="simulated time, s (default %(default)g)")
    p.add_argument("--json", metavar="FILE", help="also write the figures and time series")
    p.set_defaults(func=run)


def run(args) -> int:
    from . import _checks
    _checks.target_deg(args.target_deg)
    _checks.positive("--duration", args.duration)
    if args.command == "min_jerk":
        _checks.positive("--tf", args.tf)
        if args.tf > args.duration:
            raise _checks.bad("--tf", args.tf, f"the move must fit in --duration "
                              f"{args.duration:g} s")
    from ..simulation import playback_metrics, simulate
    from ..simulation.commands import named_command
    params = params_from_args(args)
    target = math.radians(args.target_deg)
    cmd, tf = named_command(args.command, target, args.tf, args.duration, params.servo.rate)
    res = simulate(params, cmd, args.duration)
    m = playback_metrics(res, target, tf)
    print(f"model           {params.model.type} ({params.model.form}), {params.source}")
    print(f"command         {args.command} to {args.target_deg:g} deg, {args.duration:g} s")
    print(f"final error     {m.final_error_rad:+.5f} rad ({math.degrees(m.final_error_rad):+.3f} deg)")
    print(f"overshoot       {m.overshoot_rad:.4f} rad ({math.degrees(m.overshoot_rad):.2f} deg)")
    print(f"peak tip        {m.peak_tip_m * 1000:.2f} mm")
    print(f"peak torque     {m.peak_torque_nm:.3f} N m")
    print(f"stick-slip      {res.events} events ({res.stick_events} stops, {res.slip_events} "
          f"breakaways, {res.reversals} reversals)")
    print(f"wall time       {res.wall_time_s * 1000:.2f} ms "
          f"({args.duration / max(res.wall_time_s, 1e-12):.0f}x real time)")
    if args.json:
        write_json(args.json, {
            "model": params.model.type, "command": args.command, "target_rad": target,
            "duration_s": args.duration, "metrics": m.as_dict(), "stick_slip_events": res.events,
            "wall_time_s": res.wall_time_s,
            "series": {"t": res.t, "theta_c": res.theta_c, "theta": res.theta,
                       "theta_dot": res.theta_dot, "tip": res.tip, "tau": res.tau}})
    return 0
