# ROS 2 parameters of the flexlink nodes, for `--ros-args --params-file config/ros_params.yaml`
# and launch/flexlink.launch.py. `/**/NAME` matches the node in any namespace (the launch file
# puts them under /flexlink). Physics, servo gains and rates come from the parameter YAML named
# by params_file ('' = the shipped config/testbed.yaml); the values below are the defaults.
# Every value is checked when the node starts and when it is changed at run time.
# Time follows `mode` (docs/ros_graph.md): lockstep nodes run on the plant's /clock (they set
# use_sim_time true themselves), real-time nodes on the wall clock (use_sim_time:=true is
# overridden with a warning: nothing publishes /clock in real time).
/**/plant:
  ros__parameters:
    params_file: ""           # testbed parameter YAML ('' = config/testbed.yaml)
    mode: lockstep            # lockstep (deterministic, plant owns /clock) | realtime (wall clock)
    watchdog_timeout: 0.1     # s of plant time without effort_command -> zero torque
    publish_state: true       # also publish the true state on plant/state
    lockstep_timeout: 1.0     # wall s without the servo's answer -> run on in real time
    duration: 0.0             # s of plant time, then stop (0 = until stopped)
    wait_for_observers: 0     # lockstep: recorders to wait for on joint_states before t = 0
    initial_theta: 0.0        # rad, hub angle at t = 0
    on_model_limit: rest      # model left its validity range: rest (run on) | stop (exit 3)
    # sensor_rate: 50.0       # Hz, joint_states rate (default: params file sensor.rate)

/**/servo:
  ros__parameters:
    params_file: ""
    mode: lockstep
    # kp, kd, rate default to the params file's servo.kp, servo.kd, servo.rate:
    # kp: 1.2579              # N m/rad, > 0
    # kd: 0.08551             # N m s/rad
    # rate: 50.0              # Hz (real time; in lockstep it must be the file's servo.rate)
    wait_for_observers: 0     # lockstep: recorders the first torques wait for (at most 2 s)

/**/player:
  ros__parameters:
    params_file: ""
    mode: lockstep
    trajectory_file: ""       # JSON (t, theta_c) or CSV t,theta_c; '' = the trajectory topic
    autostart: false          # play as soon as a trajectory is loaded (else call ~/start)
    hold_position: 0.0        # rad, held while no trajectory is loaded
    wait_for_trajectory: false  # publish nothing until a trajectory is loaded
    wait_for_observers: 0     # lockstep: recorders the first commands wait for (at most 2 s)

/**/optimizer:
  ros__parameters:
    params_file: ""           # testbed parameter YAML ('' = config/testbed.yaml)
    start_from: servo         # servo: plan from the servo's last setpoint | parameter: `start`
    start: 0.0                # rad, the start when start_from is parameter (or no servo)

/**/recorder:
  ros__parameters:
    use_sim_time: true        # log on /clock (lockstep); wall clock when nothing publishes it
    params_file: ""           # stored in the bag's run metadata ('' = none)
