<?xml version="1.0" encoding="UTF-8"?>
<!--
  SROS2 access control policy (format 0.2.0) of fayet_node, at the root namespace with its
  default topic names; with remappings or a namespace, write the names as the node sees them
  (test/test_node_security.py checks this list against a running node's graph). Two enclaves:

  - /fayet_ros/fayet_node: what the node itself publishes, subscribes and answers (both pose
    sources: pose, or joint_states + robot_description).
  - /fayet_ros/operator: an example client that reads the estimate and calls ~/save, ~/reset
    and the read-only parameter services, but may not set parameters.

  ros2 security create_keystore KEYSTORE
  ros2 security create_enclave KEYSTORE /fayet_ros/fayet_node
  ros2 security create_permission KEYSTORE /fayet_ros/fayet_node config/sros2/fayet_node.policy.xml
  (likewise /fayet_ros/operator), then start each with ROS_SECURITY_KEYSTORE=KEYSTORE
  ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce and its enclave path given as the ROS
  argument "enclave" (README.md, Security).
-->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/fayet_ros/fayet_node">
      <profiles>
        <profile ns="/" node="fayet_node">
          <topics subscribe="ALLOW">
            <topic>pose</topic>
            <topic>wrench</topic>
            <topic>joint_states</topic>
            <topic>robot_description</topic>
            <topic>/clock</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>inertia</topic>
            <topic>~/pseudo_inertia</topic>
            <topic>~/bias</topic>
            <topic>~/contact_wrench</topic>
            <topic>~/markers</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/reset</service>
            <service>~/save</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/fayet_ros/operator">
      <profiles>
        <profile ns="/" node="operator">
          <topics subscribe="ALLOW">
            <topic>inertia</topic>
            <topic>/fayet_node/pseudo_inertia</topic>
            <topic>/fayet_node/bias</topic>
            <topic>/fayet_node/markers</topic>
            <topic>/diagnostics</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services request="ALLOW">
            <service>/fayet_node/reset</service>
            <service>/fayet_node/save</service>
            <service>/fayet_node/describe_parameters</service>
            <service>/fayet_node/get_parameters</service>
            <service>/fayet_node/list_parameters</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
