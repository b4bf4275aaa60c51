"""A test-process client of one node's Trigger service and its parameter services.

Shared by test_optimizer_node.py (~/optimize) and test_experiment_node.py
(~/design_experiment): both drive the optimizer node over real DDS the way a user does,
by setting parameters, calling the Trigger service and listening on the trajectory topic.
Needs an initialised rclpy context (the ``ros_context`` fixture).
"""
from __future__ import annotations

import time

import rclpy
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory


class ServiceClient:
    """Trigger, set/get parameters of ``node`` and a (late-joining) trajectory subscriber.

    Parameters
    ----------
    name : str
        Name of the client's own node.
    service : str
        Full name of the Trigger service.
    node : str
        Full name of the served node (its ``<node>/set_parameters`` and ``/get_parameters``).
    topic : str
        The trajectory topic; ``subscribe()`` listens on it (transient local, so a subscriber
        that joins after the publication still gets it).
    """

    def __init__(self, name: str, service: str, node: str, topic: str):
        self.node = Node(name)
        self.topic = topic
        self.trigger = self.node.create_client(Trigger, service)
        self.set_params = self.node.create_client(SetParameters, f"{node}/set_parameters")
        self.get_params = self.node.create_client(GetParameters, f"{node}/get_parameters")
        self.trajectories: list[JointTrajectory] = []

    def wait(self, timeout: float = 30.0) -> None:
        for c in (self.trigger, self.set_params, self.get_params):
            assert c.wait_for_service(timeout_sec=timeout), f"{c.srv_name} did not appear"

    def call(self, client, request, timeout: float = 60.0):
        future = client.call_async(request)
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=timeout)
        assert future.done(), f"{client.srv_name}: no answer in {timeout} s"
        return future.result()

    def call_trigger(self, timeout: float = 120.0) -> Trigger.Response:
        return self.call(self.trigger, Trigger.Request(), timeout)

    def set(self, **values) -> list:
        req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                for k, v in values.items()])
        return self.call(self.set_params, req, 30.0).results

    def subscribe(self) -> None:
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(JointTrajectory, self.topic, self.trajectories.append,
                                      qos)

    def spin_until(self, predicate, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while not predicate() and time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)
        return predicate()

    def destroy(self) -> None:
        self.node.destroy_node()
