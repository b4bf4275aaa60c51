"""Bring up the simulated flexible link testbed under one namespace.

    ros2 launch flexlink_ros flexlink.launch.py namespace:=flexlink

Parameters come from share/flexlink_ros/config/ros_params.yaml. The clock follows each node's
``mode``: in lockstep (the default) plant, servo and player run on the plant's /clock (they
set use_sim_time themselves), in real time on the wall clock; the recorder logs on /clock when
a lockstep plant publishes it, else on the wall clock. See docs/ros_graph.md.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

NODES = ('plant', 'servo', 'player', 'optimizer', 'recorder')


def generate_launch_description():
    params = os.path.join(
        get_package_share_directory('flexlink_ros'), 'config', 'ros_params.yaml')
    namespace = LaunchConfiguration('namespace')
    nodes = [
        Node(
            package='flexlink_ros',
            executable=name,
            name=name,
            namespace=namespace,
            # the loop waits for the recorder this launch starts (a lockstep run would
            # otherwise start before it records)
            parameters=[params] + ([{'wait_for_observers': 1}]
                                   if name in ('plant', 'servo', 'player') else []),
            output='screen',
            emulate_tty=True,
        )
        for name in NODES
    ]
    return LaunchDescription([
        DeclareLaunchArgument(
            'namespace', default_value='flexlink',
            description='Namespace for all flexlink nodes'),
        *nodes,
    ])
