"""Robot stacks: URDF models, chains and vectorised forward kinematics, recorded TF, the joint-
state pose source of the node."""
