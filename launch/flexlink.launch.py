"""Bring up the simulated flexible link testbed under one namespace.

    ros2 launch flexlink_ros flexlink.launch.py namespace:=flexlink

Every node runs on simulated time (use_sim_time, following /clock) and reads its
parameters from share/flexlink_ros/config/ros_params.yaml.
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
            parameters=[params, {'use_sim_time': True}],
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
