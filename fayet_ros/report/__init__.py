"""Every output of an identification: JSON, table, plot, URDF and ros2_control YAML, the node's
status text, the estimate as shapes."""
