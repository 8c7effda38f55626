"""``fayet_excite``: the motion that identifies a payload best on a given robot, designed from
its URDF and limits, with the accuracy it will give (docs/method.md §8).

ROS-free (numpy, scipy): :mod:`.motion` (the body's motion along a chain), :mod:`.fourier`
(the finite Fourier series, its bounds), :mod:`.information` (the information of the
identification, the accuracy it predicts), :mod:`.limits` (the joint limits and their dense
check), :mod:`.design` (the optimisation), :mod:`.static` (static poses), :mod:`.trajectory`
(sampling, CSV, YAML, the report). The console script is :mod:`fayet_ros.cli.excite`; the
trajectory is sent by :mod:`fayet_ros.ros.excite`, the estimate shown by
:mod:`fayet_ros.report.markers`.
"""
