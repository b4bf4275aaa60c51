"""What the plant, servo and player nodes do, in plain Python (no ROS import).

:mod:`flexlink_ros.loop.cores` holds the plant, servo and player cores, the trajectory
loader and :func:`~flexlink_ros.loop.cores.reference_run`; :mod:`flexlink_ros.loop.lockstep`
the plant's side of the lockstep tick protocol. The ROS nodes in :mod:`flexlink_ros.nodes` are
thin adapters over them.
"""
