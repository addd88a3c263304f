<?xml version="1.0" encoding="UTF-8"?>
<!--
  SROS2 access-control policy of the tyre_soil_ros loop (one wheel, root namespace).

  Only the controller may publish the actuator commands (command/actuator_force,
  command/tyre_pressure); the estimator only listens to command/actuator_force (a known input)
  and the simulator (the vehicle side) only subscribes to the commands. Sensor topics are
  published only by the simulator (on a vehicle: the sensor drivers), estimates only by the
  estimator. Every node may publish /diagnostics and use its own parameter services.

  Generate the permissions from it (doc/robustness.md, "Running under SROS2"):
    ros2 security create_permission <keystore> /tyre_soil_ros/controller config/sros2_policy.xml
  Relative topic names resolve against the profile's namespace (ns="/"); /clock,
  /diagnostics, /rosout and /parameter_events are global; ~name is a node-private service.
  For a namespaced wheel (__ns:=/wheel_fl) set ns="/wheel_fl" in every profile (and use
  enclaves such as /tyre_soil_ros/wheel_fl/controller).
  Format: https://github.com/ros2/sros2 (policy.xsd, version 0.2.0).
-->
<policy version="0.2.0"
  xmlns:xi="http://www.w3.org/2001/XInclude">
  <enclaves>

    <!-- Simulator: the vehicle side. Publishes sensors, ground truth, /clock; reads commands. -->
    <enclave path="/tyre_soil_ros/simulator">
      <profiles>
        <profile ns="/" node="simulator">
          <topics publish="ALLOW">
            <topic>sensors/wheel</topic>
            <topic>sensors/deflection</topic>
            <topic>sensors/load</topic>
            <topic>sensors/tyre_pressure</topic>
            <topic>ground_truth/joint_states</topic>
            <topic>ground_truth/sinkage</topic>
            <topic>ground_truth/deflection</topic>
            <topic>ground_truth/soil_stiffness</topic>
            <topic>ground_truth/tyre_pressure</topic>
            <topic>/clock</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>command/actuator_force</topic>
            <topic>command/tyre_pressure</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics publish="DENY" subscribe="DENY">
            <topic>estimate/*</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
            <service>~get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <!-- Estimator: reads sensors and the force command; publishes estimates. -->
    <enclave path="/tyre_soil_ros/estimator">
      <profiles>
        <profile ns="/" node="estimator">
          <topics subscribe="ALLOW">
            <topic>sensors/wheel</topic>
            <topic>sensors/deflection</topic>
            <topic>sensors/load</topic>
            <topic>sensors/tyre_pressure</topic>
            <topic>command/actuator_force</topic>
            <topic>/clock</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>estimate/sinkage</topic>
            <topic>estimate/deflection</topic>
            <topic>estimate/soil_stiffness</topic>
            <topic>estimate/joint_states</topic>
            <topic>estimate/innovation</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics publish="DENY">
            <topic>command/*</topic>
          </topics>
          <services reply="ALLOW">
            <service>~reset</service>
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
            <service>~get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <!-- Controller: the only publisher of command/*. -->
    <enclave path="/tyre_soil_ros/controller">
      <profiles>
        <profile ns="/" node="controller">
          <topics subscribe="ALLOW">
            <topic>estimate/sinkage</topic>
            <topic>estimate/deflection</topic>
            <topic>sensors/load</topic>
            <topic>/clock</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>command/actuator_force</topic>
            <topic>command/tyre_pressure</topic>
            <topic>controller/state</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~describe_parameters</service>
            <service>~get_parameter_types</service>
            <service>~get_parameters</service>
            <service>~list_parameters</service>
            <service>~set_parameters</service>
            <service>~set_parameters_atomically</service>
            <service>~get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <!-- An operator's tools (ros2 param, ros2 topic echo): read everything, command nothing. -->
    <enclave path="/tyre_soil_ros/operator">
      <profiles>
        <profile ns="/" node="operator">
          <topics subscribe="ALLOW">
            <topic>*</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics publish="DENY">
            <topic>command/*</topic>
            <topic>sensors/*</topic>
            <topic>estimate/*</topic>
          </topics>
          <services request="ALLOW">
            <service>*</service>
          </services>
        </profile>
      </profiles>
    </enclave>

  </enclaves>
</policy>
