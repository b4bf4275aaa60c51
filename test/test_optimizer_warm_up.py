"""The optimizer node's start-up load of the simulation kernel (flexlink_ros.nodes.optimizer
.warm_kernel): what it reports, with the kernel on and switched off (no DDS needed)."""
from __future__ import annotations

import pytest

from flexlink_ros.params import testbed_params

pytest.importorskip("rclpy", reason="the ROS wheels are not installed")

from flexlink_ros.nodes.optimizer import KERNEL_READY, warm_kernel  # noqa: E402


def test_warm_kernel_loads_the_playback_and_batch_entries():
    from flexlink_ros.simulation import kernel
    if not kernel.available():
        pytest.skip("the compiled kernel is off here")
    covered, seconds, compiled = warm_kernel(testbed_params(), batch=True)
    assert covered and seconds >= 0 and compiled >= 0
    assert KERNEL_READY == "simulation kernel ready"   # the line tests and users wait for


def test_warm_kernel_with_the_kernel_switched_off_does_nothing(monkeypatch):
    monkeypatch.setenv("FLEXLINK_KERNEL", "0")
    assert warm_kernel(testbed_params())[::2] == (False, 0)
