"""flexlink bringup: the same as flexlink-bringup (the ROS graph of the simulated testbed)."""
from __future__ import annotations

import argparse

from ..nodes.bringup import ENV_HELP, add_arguments


def register(sub) -> None:
    p = sub.add_parser("bringup", help="run the ROS 2 graph (plant, servo, player, ...)",
                       description="Start plant, servo and player (and optionally the recorder "
                       "and the optimizer) as node processes, play a command for --duration "
                       "seconds of simulation time and stop them cleanly. Same as "
                       "flexlink-bringup.", epilog=ENV_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..nodes.bringup import exit_if_dds_hung
    from ..nodes.bringup import run as run_bringup

    code = run_bringup(args)  # imports rclpy only for --single-process / --with-optimizer
    exit_if_dds_hung(code)
    return code
