"""flexlink replay: play a recorded theta_c again and compare the replay with the recording."""
from __future__ import annotations

import json
import math
import os
import shlex
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from ..contract import NAMESPACE
from ..errors import BagError, FlexlinkError
from ..params import dump_params, load_params, params_from_dict
from ._common import write_json


def register(sub) -> None:
    p = sub.add_parser("replay", help="play a bag's recorded theta_c again (simulator or ROS "
                       "graph) and compare",
                       description="Read the bag's Recording and play its theta_c again with the "
                       "parameter file given by --params or stored in the bag: through the "
                       "offline simulator (default; the same Plant, Sensor and 50 Hz PD law as "
                       "the graph) or, with --graph, through the ROS graph (flexlink-bringup "
                       "with the recorder). The replay is written as a new bag and compared "
                       "with the recording sample by sample (RMSE and max difference of theta, "
                       "theta_dot, tip and tau).")
    p.add_argument("bag", help="recorded bag directory")
    p.add_argument("--params", metavar="YAML",
                   help="parameter file (default: the one stored in the bag)")
    p.add_argument("--output", metavar="BAG",
                   help="bag to write the replay to; '{stamp}' allowed, never overwritten "
                   "(default: out/replay/NAME_replay_{stamp} in the current directory, NAME "
                   "the recorded bag's folder name: never beside the recording)")
    p.add_argument("--no-output", action="store_true",
                   help="offline replay: compare only, write no bag")
    p.add_argument("--graph", action="store_true",
                   help="play through the ROS graph (plant, servo, player node processes, "
                   "lockstep unless --rate) and record it")
    p.add_argument("--rate", type=float, metavar="X",
                   help="with --graph: real-time playback (wall-clock timers, like hardware); "
                   "the graph runs real time only, so X must be 1")
    p.add_argument("--timeout", type=float, default=600.0, metavar="S",
                   help="with --graph: give up after S wall seconds (default 600)")
    p.add_argument("--namespace", default=NAMESPACE, help="graph namespace in the bag")
    p.add_argument("--json", metavar="FILE", help="also write the comparison as JSON")
    p.set_defaults(func=run)


def _params_for(args, rec):
    import yaml
    if args.params:
        return load_params(args.params), args.params
    if not rec.params_yaml:
        raise BagError(f"{args.bag}: the bag stores no parameter file; pass --params YAML")
    try:
        raw = yaml.safe_load(rec.params_yaml)
    except yaml.YAMLError as exc:
        raise BagError(f"{args.bag}: the stored params.yaml is not valid YAML: {exc}") from None
    return params_from_dict(raw, source=f"{args.bag}:params.yaml"), None


def _bringup_command() -> list[str]:
    script = Path(sys.executable).parent / "flexlink-bringup"
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-c",
            "import sys; from flexlink_ros.nodes.bringup import main; sys.exit(main())"]


def replay_graph(rec, params, out: Path, *, realtime: bool, namespace: str,
                 timeout: float) -> Path:
    """Play ``rec.theta_c`` through flexlink-bringup (plant, servo, player, recorder)."""
    with tempfile.TemporaryDirectory(prefix="flexlink-replay-") as tmp:
        return _replay_graph(rec, params, out, Path(tmp), realtime=realtime,
                             namespace=namespace, timeout=timeout)


def _replay_graph(rec, params, out: Path, work: Path, *, realtime: bool, namespace: str,
                  timeout: float) -> Path:
    import numpy as np
    params_path = work / "params.yaml"
    dump_params(params, params_path, header=f"parameters of the replay of {rec.name}")
    traj = work / "theta_c.json"
    traj.write_text(json.dumps({"t": (np.arange(len(rec)) / rec.rate).tolist(),
                                "theta_c": np.asarray(rec.theta_c).tolist()}))
    argv = _bringup_command() + ["--params", str(params_path), "--trajectory-file", str(traj),
                                 "--duration", repr(rec.duration), "--record", str(out),
                                 "--namespace", namespace, "--timeout", repr(timeout)]
    if realtime:
        argv.append("--realtime")
    theta0 = float(rec.meta.get("true_state", {}).get("theta", rec.theta)[0])
    if abs(theta0) > 1e-12:
        argv += ["--ros-args", "-p", f"initial_theta:={theta0!r}"]
    print(f"running: {shlex.join(argv)}", flush=True)
    # its own process group: on Ctrl-C or a hang, bringup and its nodes are stopped together
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        code = proc.wait(timeout=timeout + 30)
    except BaseException:
        for sig, wait in ((signal.SIGINT, 15), (signal.SIGKILL, None)):
            try:
                os.killpg(proc.pid, sig)
                proc.wait(timeout=wait)
                break
            except (ProcessLookupError, subprocess.TimeoutExpired):
                continue
        raise
    if code != 0:
        raise FlexlinkError(f"flexlink-bringup failed (exit code {code}); the graph replay is "
                            "incomplete")
    if not out.is_dir():
        raise BagError(f"{out}: the graph run wrote no bag")
    return out


def run(args) -> int:
    from ..bags import compare_recordings, read_recording, replay_offline, write_bag_from_sim
    from ..bags.writer import resolve_bag_path
    rec = read_recording(args.bag, namespace=args.namespace)
    params, params_file = _params_for(args, rec)
    if args.rate is not None and not args.graph:
        raise FlexlinkError("--rate is for --graph playback")
    if args.rate is not None and not math.isclose(args.rate, 1.0):
        raise FlexlinkError(f"--rate {args.rate:g}: the graph plays in real time (--rate 1) or "
                            "in lockstep as fast as it can (no --rate); other speeds would "
                            "change the physics the timers emulate")
    name = Path(os.fspath(args.bag).rstrip("/")).name
    if name.endswith(".mcap"):
        name = Path(os.fspath(args.bag)).parent.name or Path(name).stem
    out_pattern = args.output or os.path.join("out", "replay", f"{name}_replay_{{stamp}}")
    out_path = None
    if args.graph:
        out_path = resolve_bag_path(out_pattern)
        replay_graph(rec, params, out_path, realtime=args.rate is not None,
                     namespace=args.namespace, timeout=args.timeout)
        again = read_recording(out_path, namespace=args.namespace)
        # real time starts playback at an arbitrary tick: line up the commands (up to 2 s)
        cmp = compare_recordings(rec, again, max_lag=int(2 * rec.rate) if args.rate else 0)
        cmp.replayed = f"{out_path} (ROS graph, {'real time' if args.rate else 'lockstep'})"
    else:
        res, cmp = replay_offline(rec, params)
        cmp.replayed = "offline simulator"
        if not args.no_output:
            command = shlex.join(["flexlink", "replay", args.bag] +
                                 (["--params", args.params] if args.params else []) +
                                 ["--output", out_pattern])
            out_path = write_bag_from_sim(res, out_pattern, params, namespace=args.namespace,
                                          command=command, params_file=params_file,
                                          description=f"offline replay of {args.bag}")
            cmp.replayed = f"{out_path} (offline simulator)"
    print(cmp.format())
    filled = {k: v for k, v in rec.meta.get("filled", {}).items() if v}
    if filled:
        print(f"note: ticks of the recording filled by interpolation: {filled}")
    if args.json:
        write_json(args.json, {**cmp.as_dict(), "output": str(out_path) if out_path else None,
                               "mode": "graph" if args.graph else "offline",
                               "filled": rec.meta.get("filled", {})})
    return 0
