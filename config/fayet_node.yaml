# fayet_node parameters: every one, at its default (ros2 run fayet_ros fayet_node
# --ros-args --params-file config/fayet_node.yaml). Numbers may be written as integers
# where a float is expected (window: 2). Written by scripts/settings_table.py.
/**/fayet_node:
  ros__parameters:
    # Axes of the wrench: 'body' (a body-mounted F/T sensor) or 'world' (e.g. a force plate,
    # moment transferred to the body origin). A change restarts the sums. ['body' or 'world']
    wrench_frame: 'body'
    # 'auto': decided from the data (a negative mass is impossible); 1: the wrench is what acts
    # on the body; -1: the sensor reports the reaction, the load on itself (the sign of most F/T
    # sensors). A change restarts the sums. ['auto', 1 or -1]
    wrench_sign: 'auto'
    # The sensor's constant offset: 'estimate' it jointly with the inertia, 'zero' (the sensor
    # is zeroed), or 'auto': estimate for body-frame wrenches, zero for world-frame ones. A
    # change restarts the sums. ['auto', 'estimate' or 'zero']
    bias: 'auto'
    # Seconds added to the wrench stamps to put them on the pose clock (a sensor whose stamps
    # are 4 ms late: -0.004); 'auto': estimated from the data, and once identified and above 1
    # ms put on the stamps (the sums start again). A change restarts the sums. ['auto' or
    # seconds]
    time_offset: 'auto'
    # At a payload change (a grasp, a release, a tool change: the residual jumps and a new rigid
    # body explains it): 'reset' starts a new estimate (m = 0 on inertia until it is
    # identified), 'warn' logs it and goes on, 'off' does not test for one. ['reset', 'warn' or
    # 'off']
    on_change: 'reset'
    # How ~/contact_wrench is computed: 'causal' publishes one per input wrench from its
    # callback (the gravity part from the newest pose, the accelerations from a causal fit
    # lagging contact_delay); 'smoothed' publishes the low-passed residual of the filtered
    # samples, about a second later, in bursts (less noise, no lag). Applies live. ['causal' or
    # 'smoothed']
    contact_filter: 'causal'
    # Delay [s] of the causal fit of the accelerations in ~/contact_wrench (contact_filter
    # causal): longer averages out more pose noise and lags more. Applies live.
    contact_delay: 0.005
    # Gravitational acceleration in the world frame [m/s^2]. A change restarts the sums. [3
    # finite numbers]
    gravity: [0.0, 0.0, -9.81]
    # Seconds of data (header stamps) between two estimates; applies live.
    window: 1.0
    # Forgetting half-life [s of data] for slowly changing payloads; 0 = off (all data count the
    # same). Applies live. [0, or > min_duration * ln 2]
    half_life: 0.0
    # Seconds of data in the sums before the first estimate is published.
    min_duration: 3.0
    # Low-pass cut-off applied to both sides of the equation [Hz]; 0 = no filter. A change
    # restarts the sums.
    cutoff: 4.0
    # How long [s of data] messages are held so that late ones fall into order. A change
    # restarts the sums.
    latency: 0.5
    # Stamps that step back by more than this [s] and stay back (a looped bag, a restarted
    # clock) start a new stream; the sums are kept. A change restarts them. [> latency]
    jump: 1.0
    # A wrench sample further than this many robust standard deviations from its neighbours is
    # dropped as a spike; 0 = off. A change restarts the sums. [0, or >= 3]
    spike_gate: 8.0
    # Half-width of the finite-difference stencil of the accelerations. A change restarts the
    # sums.
    stencil: 3
    # A pose or wrench interval longer than this [s] is a dropout (no derivative or wrench
    # average across it). A change restarts the sums.
    max_gap: 0.05
    # The box the mass lies in, body frame [m]: xmin, ymin, zmin, xmax, ymax, zmax; six zeros =
    # none. Changes restart nothing but the solve. [6 numbers, min < max on each axis, or all 0]
    bounding_box: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # The axis-aligned ellipsoid the mass lies in, body frame [m]: centre cx, cy, cz and semi-
    # axes ax, ay, az; six zeros = none. Changes restart nothing but the solve. [6 numbers,
    # semi-axes > 0, or all 0]
    bounding_ellipsoid: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # A mesh or point cloud (PLY/STL/OBJ, body frame, m) the mass lies in; '' = none. Read at
    # start-up (read-only: no file is read at the word of the network).
    shape_file: ''
    # A prior body: a closed mesh at uniform density (scaled to the identified mass), a URDF
    # <inertial> (FILE.urdf or FILE.urdf#LINK) or an earlier run's JSON; '' = none. Read at
    # start-up (read-only).
    prior_file: ''
    # The prior body's weight relative to the data's noise: a number > 0, or 'auto' (chosen from
    # the data by the evidence). Applies live. ['auto' or a number > 0]
    prior_weight: 'auto'
    # The body frame B: header.frame_id of the published estimate and, with pose_source
    # 'joint_states', the link whose pose forward kinematics computes (the wrench is moved into
    # it from its own frame when they differ); '' = the wrench messages' header.frame_id. A
    # change restarts the sums with joint states.
    body_frame: ''
    # Where the body pose comes from: 'pose' (PoseStamped on pose) or 'joint_states'
    # (sensor_msgs/JointState on joint_states, by forward kinematics of the URDF). ['pose' or
    # 'joint_states']
    pose_source: 'pose'
    # With pose_source 'joint_states': the robot's URDF file; '' = the URDF on robot_description
    # (std_msgs/String, transient local, as robot_state_publisher offers it). Read-only.
    urdf_file: ''
    # A robot_description larger than this (bytes, serialized: the URDF and 9) is refused
    # unread. Read-only.
    max_description_size: 2000000
    # With pose_source 'joint_states': the world frame W (a link of the URDF, fixed in the
    # world); '' = the URDF's root link. A change restarts the sums.
    base_frame: ''
    # When no message has arrived for this long [s, wall clock], process the data to their end
    # (the end of a bag); 0 = never.
    flush_after: 1.0
    # Diagnostics warn when the condition number of the normal matrix exceeds this (poor
    # excitation).
    max_condition: 1000.0
    # Path of the file the running sums are saved to and resumed from; '' = none. The folder
    # must exist. Read-only.
    state_file: ''
    # Seconds of data between two saves of the state file, to the nearest window (a kill -9
    # loses at most this plus the latency); 0 = every window. Applies live.
    state_period: 0.0
    # The folder ~/save writes into; '' = the folder of save_path when that is absolute, else of
    # state_file, else $ROS_HOME/fayet_ros ($ROS_HOME default ~/.ros). Read-only.
    output_dir: ''
    # Where ~/save writes the estimate: <save_path>.urdf, .yaml (ros2_control) and .json, in
    # output_dir (relative: to it); '' = <output_dir>/<state_file's name without .npz>, or
    # without a state file <output_dir>/<node name>. A path outside output_dir (symlinks
    # resolved) is refused.
    save_path: ''
    # The <link> name of the URDF that ~/save writes.
    link_name: 'payload'
    # Subscription queue depth (messages) of pose and wrench. Read-only.
    queue_depth: 5000
    # A pose, wrench or joint state message larger than this (bytes, serialized) is dropped
    # undecoded and counted (rejected: *_too_large). Read-only.
    max_message_size: 65536
