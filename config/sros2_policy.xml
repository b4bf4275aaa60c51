<?xml version="1.0" encoding="UTF-8"?>
<!--
  SROS2 access-control policy for the flexlink graph under the namespace /flexlink
  (format: the SROS 2 policy schema, version 0.2.0, as read by `ros2 security`).
  One enclave per node. Only the servo may publish /flexlink/effort_command (the motor
  torque); only the plant may publish the measurements and /clock; only the player may
  publish the setpoint /flexlink/command; only the optimizer may publish trajectories.
  The recorder may only subscribe. Anything not allowed here is denied.
  Use it with a full ROS 2 install (the PyPI wheels' Fast DDS has no DDS security):
    ros2 security generate_artifacts -k keystore -p config/sros2_policy.xml
  Recipe and checks: docs/security.md.
-->
<policy version="0.2.0">
  <enclaves>

    <enclave path="/flexlink/plant">
      <profiles>
        <profile ns="/flexlink" node="plant">
          <topics publish="ALLOW">
            <topic>/flexlink/joint_states</topic>
            <topic>/flexlink/plant/state</topic>
            <topic>/flexlink/plant/link_shape</topic>
            <topic>/clock</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/flexlink/effort_command</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>/flexlink/plant/describe_parameters</service>
            <service>/flexlink/plant/get_parameter_types</service>
            <service>/flexlink/plant/get_parameters</service>
            <service>/flexlink/plant/list_parameters</service>
            <service>/flexlink/plant/set_parameters</service>
            <service>/flexlink/plant/set_parameters_atomically</service>
            <service>/flexlink/plant/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <enclave path="/flexlink/servo">
      <profiles>
        <profile ns="/flexlink" node="servo">
          <topics publish="ALLOW">
            <topic>/flexlink/effort_command</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/flexlink/joint_states</topic>
            <topic>/flexlink/command</topic>
            <topic>/clock</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>/flexlink/servo/last_setpoint</service>
            <service>/flexlink/servo/describe_parameters</service>
            <service>/flexlink/servo/get_parameter_types</service>
            <service>/flexlink/servo/get_parameters</service>
            <service>/flexlink/servo/list_parameters</service>
            <service>/flexlink/servo/set_parameters</service>
            <service>/flexlink/servo/set_parameters_atomically</service>
            <service>/flexlink/servo/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <enclave path="/flexlink/player">
      <profiles>
        <profile ns="/flexlink" node="player">
          <topics publish="ALLOW">
            <topic>/flexlink/command</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/flexlink/trajectory</topic>
            <topic>/flexlink/joint_states</topic>
            <topic>/clock</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services request="ALLOW">
            <service>/flexlink/servo/last_setpoint</service>
          </services>
          <services reply="ALLOW">
            <service>/flexlink/player/start</service>
            <service>/flexlink/player/stop</service>
            <service>/flexlink/player/play</service>
            <service>/flexlink/player/describe_parameters</service>
            <service>/flexlink/player/get_parameter_types</service>
            <service>/flexlink/player/get_parameters</service>
            <service>/flexlink/player/list_parameters</service>
            <service>/flexlink/player/set_parameters</service>
            <service>/flexlink/player/set_parameters_atomically</service>
            <service>/flexlink/player/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <enclave path="/flexlink/optimizer">
      <profiles>
        <profile ns="/flexlink" node="optimizer">
          <topics publish="ALLOW">
            <topic>/flexlink/trajectory</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>/flexlink/optimizer/optimize</service>
            <service>/flexlink/optimizer/describe_parameters</service>
            <service>/flexlink/optimizer/get_parameter_types</service>
            <service>/flexlink/optimizer/get_parameters</service>
            <service>/flexlink/optimizer/list_parameters</service>
            <service>/flexlink/optimizer/set_parameters</service>
            <service>/flexlink/optimizer/set_parameters_atomically</service>
            <service>/flexlink/optimizer/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <enclave path="/flexlink/recorder">
      <profiles>
        <profile ns="/flexlink" node="recorder">
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/flexlink/*</topic>
            <topic>/clock</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>/flexlink/recorder/describe_parameters</service>
            <service>/flexlink/recorder/get_parameter_types</service>
            <service>/flexlink/recorder/get_parameters</service>
            <service>/flexlink/recorder/list_parameters</service>
            <service>/flexlink/recorder/set_parameters</service>
            <service>/flexlink/recorder/set_parameters_atomically</service>
            <service>/flexlink/recorder/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <!-- an operator's tools (ros2 service call, Foxglove bridge, ros2 bag record): may
         watch everything and start/stop/optimize, but never publish a torque or a setpoint -->
    <enclave path="/flexlink/operator">
      <profiles>
        <profile ns="/" node="operator">
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/flexlink/*</topic>
            <topic>/clock</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics publish="DENY">
            <topic>/flexlink/effort_command</topic>
            <topic>/flexlink/command</topic>
          </topics>
          <services request="ALLOW">
            <service>/flexlink/player/start</service>
            <service>/flexlink/player/stop</service>
            <service>/flexlink/player/play</service>
            <service>/flexlink/optimizer/optimize</service>
            <service>/flexlink/servo/last_setpoint</service>
            <service>/flexlink/*/describe_parameters</service>
            <service>/flexlink/*/get_parameter_types</service>
            <service>/flexlink/*/get_parameters</service>
            <service>/flexlink/*/list_parameters</service>
          </services>
        </profile>
      </profiles>
    </enclave>

  </enclaves>
</policy>
