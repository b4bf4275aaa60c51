"""flexlink_ros: the UNM single flexible link testbed as a ROS 2 Jazzy package.

Plain-Python cores (params, model, simulation, optimization, identification, diagnosis, bags)
with thin ROS 2 nodes over them (flexlink_ros.nodes) and a command line (flexlink).
"""
__version__ = "0.1.0"
