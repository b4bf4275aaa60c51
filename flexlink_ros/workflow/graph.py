"""The ROS 2 graph as the main job uses it: bring-up runs, a long-lived optimizer, its services.

Every process started here runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, the job's own
ROS_DOMAIN_ID and a ROS_LOG_DIR inside the output folder; all are stopped and reaped on exit.
rclpy is imported only when the optimizer client is created.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ..errors import FlexlinkError
from ..nodes.dds import PROFILE_VARS, dds_profile_env


class GraphError(FlexlinkError):
    """A node died, a run timed out or the optimizer service failed."""


def _script(name: str) -> list[str]:
    script = Path(sys.executable).parent / name
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    module = {"flexlink-bringup": "bringup", "flexlink-optimizer": "optimizer"}[name]
    return [sys.executable, "-c",
            f"import sys; from flexlink_ros.nodes.{module} import main; sys.exit(main())"]


def graph_environment(out_dir: Path, domain_id: int) -> dict:
    """The environment of every ROS process of the job (loopback discovery, own domain)."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    for var in ("ROS_STATIC_PEERS", "ROS_DISCOVERY_SERVER", "RMW_IMPLEMENTATION"):
        env.pop(var, None)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    log_dir = out_dir / "ros_log"
    log_dir.mkdir(parents=True, exist_ok=True)
    env["ROS_LOG_DIR"] = str(log_dir)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["PYTHONUNBUFFERED"] = "1"
    env.update(dds_profile_env(env))
    return env


def _stop(proc: subprocess.Popen, wait: float = 5.0) -> int:
    """SIGINT to the process group, then SIGTERM, then SIGKILL; always reaped."""
    if proc.poll() is not None:
        return proc.returncode
    for sig, timeout in ((signal.SIGINT, wait), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            continue
    return proc.wait()


class Graph:
    """Runs of the testbed graph plus one optimizer node, all on one ROS domain."""

    def __init__(self, out_dir: Path, domain_id: int):
        self.out_dir = Path(out_dir)
        self.env = graph_environment(self.out_dir, domain_id)
        self.domain_id = domain_id
        self.logs = self.out_dir / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.optimizer: subprocess.Popen | None = None
        self._node = None
        self._context = None

    # -- bring-up runs ------------------------------------------------------------------------
    def run(self, name: str, *, params_file: Path, bag: Path, duration: float,
            trajectory_file: Path | None = None, command: str | None = None,
            target_deg: float = 90.0, timeout: float = 120.0) -> Path:
        """One recorded run through flexlink-bringup (plant, servo, player, recorder)."""
        argv = [*_script("flexlink-bringup"), "--params", str(params_file), "--record", str(bag),
                "--duration", repr(float(duration)), "--timeout", repr(float(timeout))]
        if trajectory_file is not None:
            argv += ["--trajectory-file", str(trajectory_file)]
        else:
            argv += ["--command", command or "step", "--target-deg", repr(float(target_deg))]
        out = self.logs / f"{name}.log"
        with out.open("w") as log:
            proc = subprocess.Popen(argv, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
            try:
                rc = proc.wait(timeout=timeout + 30.0)
            except subprocess.TimeoutExpired:
                rc = _stop(proc)
                raise GraphError(f"run {name}: bring-up did not finish in {timeout:.0f} s "
                                 f"(log: {out})") from None
            except BaseException:
                _stop(proc)
                raise
        if rc != 0:
            tail = "\n".join(out.read_text().splitlines()[-8:])
            raise GraphError(f"run {name}: flexlink-bringup exited with {rc} (log: {out})\n{tail}")
        if not (bag / "metadata.yaml").is_file():
            raise GraphError(f"run {name}: the recorder left no finalized bag at {bag}")
        return bag

    # -- the optimizer service ----------------------------------------------------------------
    def start_optimizer(self) -> None:
        # publish:=false: each run's player plays the design from its result file. A design
        # also published on the latched trajectory topic reaches a player late under load
        # (discovery) and, loaded mid-play, stops it: playing it would jump from where it is.
        argv = [*_script("flexlink-optimizer"), "--ros-args", "-r", "__ns:=/flexlink",
                "-p", "publish:=false"]
        log = (self.logs / "optimizer.log").open("w")
        self.optimizer = subprocess.Popen(argv, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                          stdin=subprocess.DEVNULL, start_new_session=True)
        log.close()
        import rclpy
        from rclpy.context import Context
        os.environ.update({k: self.env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE",
                                                     "ROS_DOMAIN_ID", "ROS_LOG_DIR",
                                                     *PROFILE_VARS) if k in self.env})
        self._context = Context()
        rclpy.init(context=self._context, domain_id=self.domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self._node = rclpy.create_node("flexlink_main_job", context=self._context)

    def optimize(self, *, model: str, params_file: Path, target: float, tf: float,
                 intervals: int, result_file: Path, timeout: float = 60.0,
                 extra: dict | None = None) -> dict:
        """Set the optimizer's parameters, call ~/optimize (std_srvs/Trigger), return its result.

        ``extra``: more optimizer parameters by name (e.g. the robust_* ranges).

        Returns the result JSON the node wrote (the trajectory the player will play).
        """
        return self._request("optimize", model, {
            "model": model, "params_file": str(params_file), "target": float(target),
            "tf": float(tf), "intervals": int(intervals), "result_file": str(result_file),
            **(extra or {})}, result_file, timeout)

    def design_experiment(self, *, params_file: Path, result_file: Path,
                          settings: dict, timeout: float = 180.0) -> dict:
        """Set the optimizer's experiment_* parameters (``settings``, by name), call
        ~/design_experiment (std_srvs/Trigger); returns the design JSON the node wrote.
        The experiment starts from 0 (each run's plant starts at rest there)."""
        return self._request("design_experiment", "experiment", {
            "params_file": str(params_file), "result_file": str(result_file),
            "start_from": "parameter", "start": 0.0, **settings}, result_file, timeout)

    def _request(self, service: str, what_model: str, values: dict, result_file: Path,
                 timeout: float) -> dict:
        """Set ``values`` atomically on the optimizer, call its Trigger ``service``, return the
        result file it wrote (with the answer under "service_response")."""
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        from std_srvs.srv import Trigger

        node = self._node
        executor = SingleThreadedExecutor(context=self._context)
        executor.add_node(node)
        deadline = time.monotonic() + timeout

        def spin_until(done, what: str) -> None:
            while not done():
                if self.optimizer.poll() is not None:
                    raise GraphError(f"the optimizer node died (exit {self.optimizer.returncode}; "
                                     f"log: {self.logs / 'optimizer.log'})")
                if time.monotonic() > deadline:
                    raise GraphError(f"optimizer: no answer to {what} in {timeout:.0f} s")
                executor.spin_once(timeout_sec=0.05)

        def result_of(future, what: str):
            spin_until(future.done, what)
            return future.result()

        try:
            params = AsyncParameterClient(node, "/flexlink/optimizer")
            spin_until(params.services_are_ready, "parameter services")
            result_file.unlink(missing_ok=True)
            answer = result_of(params.set_parameters_atomically(
                [Parameter(k, value=v) for k, v in values.items()]), "set_parameters")
            if not answer.result.successful:
                raise GraphError(f"optimizer rejected the problem: {answer.result.reason}")
            client = node.create_client(Trigger, f"/flexlink/optimizer/{service}")
            spin_until(client.service_is_ready, f"the {service} service")
            response = result_of(client.call_async(Trigger.Request()), service)
            node.destroy_client(client)
        finally:
            executor.remove_node(node)
            executor.shutdown()
        if not response.success:
            raise GraphError(f"optimizer ({what_model}) failed: {response.message}")
        if not result_file.is_file():
            raise GraphError(f"optimizer answered success but wrote no {result_file}")
        result = json.loads(result_file.read_text())
        result["service_response"] = json.loads(response.message)
        return result

    def close(self) -> None:
        if self._node is not None:
            self._node.destroy_node()
            self._node = None
        if self._context is not None:
            import rclpy
            rclpy.try_shutdown(context=self._context)
            self._context = None
        if self.optimizer is not None:
            _stop(self.optimizer)
            self.optimizer = None

