"""fayet_ros: identification of the ten inertia parameters of a rigid body (mass, centre of
mass, inertia tensor) from pose and wrench streams, by the Fayet global inertia tensor.

The numeric core (``inertia``, ``fayet``, ``estimator``, ``kinematics``, ``consistency``,
``uncertainty``, ``simulate``, ``cdr``) imports numpy (and scipy for the simulator) only;
``bag`` adapts rosbags, ``node`` and ``play`` adapt rclpy, ``cli`` is the command line.
"""

__version__ = '0.1.0'
