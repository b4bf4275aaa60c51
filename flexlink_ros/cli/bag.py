"""flexlink bag info | repair | export | simulate: inspect, mend, export and make bags."""
from __future__ import annotations

import math
import os
import shlex
import sys

from ..contract import NAMESPACE
from ..errors import ParameterError
from ._common import add_params_argument, params_from_args, write_json

DEFAULT_TARGET_DEG = 90.0  # target of the named commands, degrees
DEFAULT_TF = 2.0           # move time of min_jerk, s


def register(sub) -> None:
    p = sub.add_parser("bag", help="inspect, repair, export and simulate rosbag2 (MCAP) bags",
                       description="Work with the rosbag2 MCAP bags the recorder writes.")
    bsub = p.add_subparsers(dest="bag_command", metavar="ACTION", required=True)

    q = bsub.add_parser("info", help="topics, types, counts, rates, duration, run metadata",
                        description="Like `ros2 bag info`, plus message rates, offered QoS, the "
                        "run metadata (command, git revision, parameter file) and whether the "
                        "bag is complete. Exit code 1 for a damaged bag.")
    q.add_argument("bag", help="bag directory (or its .mcap file)")
    q.add_argument("--json", metavar="FILE", help="also write the information as JSON")
    q.set_defaults(func=run_info)

    q = bsub.add_parser("repair", help="rebuild the summary and metadata.yaml of a bag whose "
                        "recorder was killed",
                        description="Keep every complete, CRC-checked record up to the first "
                        "damaged byte, rewrite the .mcap with a fresh summary and write "
                        "metadata.yaml. The damaged original is kept as <file>.damaged.")
    q.add_argument("bag", help="bag directory")
    q.add_argument("--no-backup", action="store_true", help="delete the damaged original")
    q.add_argument("--force", action="store_true", help="rewrite even a sound bag")
    q.set_defaults(func=run_repair)

    q = bsub.add_parser("export", help="CSV: one row per servo tick, or one topic's raw fields",
                        description="Without --topic: the Recording on the servo tick grid "
                        "(t_s, theta_c_rad, theta_rad, theta_dot_rad_s, tau_Nm, tip_m). With "
                        "--topic: one row per message of that topic with every field.")
    q.add_argument("bag", help="bag directory (or its .mcap file)")
    q.add_argument("--csv", metavar="OUT", default="-", help="output file (default: stdout)")
    q.add_argument("--topic", help="dump this topic's raw fields instead")
    q.add_argument("--namespace", default=NAMESPACE, help="graph namespace (default "
                   "/flexlink)")
    q.set_defaults(func=run_export)

    q = bsub.add_parser("simulate", help="write the bag the recorder would record of an "
                        "offline simulated run",
                        description="Play a step or minimum-jerk command, or a trajectory file, "
                        "on the offline testbed (the same Plant, Sensor and PD law as the ROS "
                        "graph) and write the bag of it at the servo rate: /clock, joint_states, "
                        "command, effort_command, plant/state (and optionally the trajectory).")
    add_params_argument(q)
    q.add_argument("--output", required=True, metavar="BAG",
                   help="bag directory to create (never overwritten; '{stamp}' allowed)")
    q.add_argument("--command", choices=("step", "min_jerk"), default=None,
                   help="named command (default step; not with --trajectory-file)")
    q.add_argument("--trajectory-file", metavar="FILE", default=None,
                   help="play this trajectory instead of a named command: JSON with lists "
                   "\"t\" (s) and \"theta_c\" (rad), as `flexlink optimize --json` writes, or "
                   "CSV t,theta_c; resampled at the servo rate, its last value held until "
                   "--duration")
    q.add_argument("--target-deg", type=float, default=None,
                   help=f"target angle of the named command, degrees (default "
                   f"{DEFAULT_TARGET_DEG:g}; a trajectory file brings its own)")
    q.add_argument("--tf", type=float, default=None,
                   help=f"move time of min_jerk, s (default {DEFAULT_TF:g})")
    q.add_argument("--duration", type=float, default=6.0, help="simulated time, s")
    q.add_argument("--trajectory", action="store_true",
                   help="also write the command as a latched JointTrajectory")
    q.add_argument("--description", default="", help="free text stored in the run metadata")
    q.set_defaults(func=run_simulate)


def run_info(args) -> int:
    from ..bags import bag_info
    info = bag_info(args.bag)
    print(info.format())
    if args.json:
        write_json(args.json, info.as_dict())
    return 0 if info.complete else 1


def run_repair(args) -> int:
    from ..bags import repair_bag
    report = repair_bag(args.bag, backup=not args.no_backup, force=args.force)
    print(report.summary())
    return 0


def run_export(args) -> int:
    from ..bags import export_recording_csv, export_topic_csv, read_recording
    try:
        if args.topic:
            rows = export_topic_csv(args.bag, args.topic, args.csv)
        else:
            rows = export_recording_csv(read_recording(args.bag, namespace=args.namespace),
                                        args.csv)
    except BrokenPipeError:  # `... | head`: the reader left; not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    if args.csv != "-":
        print(f"wrote {rows} rows to {args.csv}")
    return 0


def simulate_command_line(args) -> str:
    """The canonical command that reproduces a `flexlink bag simulate` bag."""
    parts = ["flexlink", "bag", "simulate"]
    if args.params:
        parts += ["--params", args.params]
    if args.trajectory_file is not None:
        parts += ["--trajectory-file", args.trajectory_file]  # the path as given
    else:
        command = args.command or "step"
        target = DEFAULT_TARGET_DEG if args.target_deg is None else args.target_deg
        parts += ["--command", command, "--target-deg", f"{target:g}"]
        if command == "min_jerk":
            parts += ["--tf", f"{DEFAULT_TF if args.tf is None else args.tf:g}"]
    parts += ["--duration", f"{args.duration:g}"]
    if args.trajectory:
        parts.append("--trajectory")
    if args.description:
        parts += ["--description", args.description]
    parts += ["--output", args.output]
    return shlex.join(parts)


def _simulate_input(args, params):
    """(theta_c samples at the servo rate, target rad, move time s) of `bag simulate`."""
    from ..simulation.commands import named_command
    if args.trajectory_file is None:
        target = math.radians(DEFAULT_TARGET_DEG if args.target_deg is None else args.target_deg)
        cmd, tf = named_command(args.command or "step", target,
                                DEFAULT_TF if args.tf is None else args.tf, args.duration,
                                params.servo.rate)
        return cmd, target, tf
    # a file fixes the whole command: options that shape a named command would be ignored
    for flag, value in (("--command", args.command), ("--target-deg", args.target_deg),
                        ("--tf", args.tf)):
        if value is not None:
            raise ParameterError(f"{flag} cannot be combined with --trajectory-file (the file "
                                 "is the command: its final theta_c is the target, its length "
                                 "the move time)", file=args.trajectory_file)
    from ..loop.cores import load_trajectory_file  # ROS-free
    traj = load_trajectory_file(args.trajectory_file, params.servo.rate)
    if args.duration < traj.duration - 1e-9:
        raise ParameterError(f"the trajectory lasts {traj.duration:g} s, longer than --duration "
                             f"{args.duration:g} s", file=args.trajectory_file)
    return traj.theta_c, float(traj.theta_c[-1]), traj.duration


def run_simulate(args) -> int:
    from ..bags import bag_info, write_bag_from_sim
    from ..simulation import playback_metrics, simulate
    params = params_from_args(args)
    cmd, target, tf = _simulate_input(args, params)
    res = simulate(params, cmd, args.duration)  # holds the last sample until duration
    path = write_bag_from_sim(res, args.output, params, command=simulate_command_line(args),
                              description=args.description or None,
                              trajectory=args.trajectory)
    m = playback_metrics(res, target, tf)
    info = bag_info(path)
    print(f"wrote {path} ({info.message_count} messages, {info.size_bytes / 1024:.1f} KiB, "
          f"{info.duration_s:g} s)")
    print(f"final error {math.degrees(m.final_error_rad):+.3f} deg, peak tip "
          f"{m.peak_tip_m * 1000:.1f} mm, residual tip {m.residual_tip_max_m * 1000:.2f} mm")
    return 0
