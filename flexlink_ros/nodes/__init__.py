"""ROS 2 nodes: thin adapters over the plain-Python cores.

plant (the simulated hardware), servo (the 50 Hz PD law), player (theta_c from a trajectory),
optimizer and recorder, and bringup (the whole graph in one command). The logic they run is in
:mod:`flexlink_ros.loop`, which imports no ROS; importing this package imports no rclpy.
"""
