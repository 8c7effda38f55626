"""``fayet_excite``: the motion that identifies a payload best on a given robot, designed from
its URDF and limits, with the accuracy it will give (docs/method.md §8).

ROS-free (numpy, scipy): :mod:`.motion` (the body's motion along a chain), :mod:`.fourier`
(the finite Fourier series, its bounds), :mod:`.design` (the information of the
identification and its optimisation), :mod:`.static` (static poses), :mod:`.trajectory`
(sampling, CSV, YAML, the report), :mod:`.markers` (the estimate as shapes to show);
:mod:`.cli` is the console script, :mod:`.publish` the only module that imports rclpy.
"""
