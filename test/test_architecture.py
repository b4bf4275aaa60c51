"""Promises the code layout keeps: ROS stays in flexlink_ros/nodes/ (public rclpy API only); the
nodes' logic is in loop/."""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "flexlink_ros"
ROS_MODULES = {"rclpy", "rosgraph_msgs", "sensor_msgs", "std_srvs", "trajectory_msgs",
               "visualization_msgs", "rcl_interfaces", "builtin_interfaces", "geometry_msgs",
               "std_msgs"}


def module_level_imports(tree: ast.Module):
    """Imports executed when the module is imported (not those inside functions)."""
    stack = list(tree.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module
        stack.extend(ast.iter_child_nodes(node))


def test_nothing_outside_nodes_imports_ros_at_module_level():
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] == "nodes":
            continue
        for name in module_level_imports(ast.parse(path.read_text())):
            if name.split(".")[0] in ROS_MODULES:
                offenders.append(f"{rel}: import {name}")
    assert not offenders, offenders


def test_the_topic_contract_is_written_once():
    """'/flexlink' and the topic names are spelled in flexlink_ros/contract.py only."""
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "contract.py":
            continue
        for lineno, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#")[0]
            if '"/flexlink"' in code or "'/flexlink'" in code:
                offenders.append(f"{path.relative_to(PACKAGE)}:{lineno}")
    assert not offenders, offenders


def test_the_node_cores_import_no_ros_at_all():
    """flexlink_ros/loop/ (what the nodes do) imports no ROS module, not even inside a function."""
    loop = PACKAGE / "loop"
    assert (loop / "cores.py").exists()
    offenders = []
    for path in sorted(loop.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            offenders += [f"{path.relative_to(PACKAGE)}: import {n}" for n in names
                          if n.split(".")[0] in ROS_MODULES]
    assert not offenders, offenders


def test_no_private_rclpy_api():
    """No module imports rclpy.impl, rclpy's _rclpy binding or another private rclpy name."""
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for name in names:
                parts = name.split(".")
                if parts[0] == "rclpy" and ("impl" in parts or
                                            any(p.startswith("_") for p in parts)):
                    offenders.append(f"{rel}: import {name}")
            if isinstance(node, ast.Name) and node.id == "_rclpy":
                offenders.append(f"{rel}:{node.lineno}: _rclpy")
    assert not offenders, offenders


def test_a_loop_node_counts_as_its_owner():
    from flexlink_ros.contract import owner_node
    assert owner_node("servo" + "_loop") == "servo"
    assert owner_node("recorder") == "recorder"


def test_the_loop_nodes_start_without_scipy():
    """plant, servo, player and recorder import no scipy (about half of a node's start-up CPU,
    and every test graph starts dozens of nodes): scipy stays inside the functions of the
    hardware-grade plant that need it."""
    import subprocess
    import sys

    import pytest
    pytest.importorskip("rclpy")
    code = ("import sys\n"
            "import flexlink_ros.nodes.plant, flexlink_ros.nodes.servo\n"
            "import flexlink_ros.nodes.player, flexlink_ros.nodes.recorder\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy')[:5])\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]", done.stdout
