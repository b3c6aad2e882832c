# Default parameters of the dcreact_ros nodes (standard ros__parameters form, one block per node).
# Generated from the node schemas by `dcreact info --write-config`; do not edit by hand (a test
# compares it with the schemas). Units in brackets.

# PyBullet fake of the KUKA LWR IV+ in FRI joint-torque mode.
lwr_sim:
  ros__parameters:
    # stepping: 'lockstep' = one step per command stamped with the last published state (deterministic);
    # 'realtime' = a wall-clock timer at rate_hz with the newest command (read-only)
    mode: 'lockstep'
    # simulation rate: the time step is 1/rate_hz [Hz] (read-only)
    rate_hz: 1000.0
    # initial and ~/reset configuration, within the joint limits [rad]
    q0: [-0.44, 0.9, 0.68, -1.1, 0.2, -0.4, 1.6]
    # add the hardware's gravity compensation g(q) to /torque_command, as the LWR's FRI torque mode does
    gravity_compensation: true
    # lockstep: wall time without the command for the newest state after which the commander counts as lost
    # (an error: the simulator then runs at rate_hz without commands, the watchdog holding the arm, until one
    # arrives); never a reason to step early [s]
    command_timeout_s: 2.0
    # safety stop (brakes, latched until ~/reset) when a joint speed exceeds this factor × its URDF velocity
    # limit, like the LWR's own speed monitoring; 0 = off [1]
    velocity_stop_factor: 1.2
    # do not start before this many readers of /joint_states are matched (e.g. the suite plus a recorder)
    # (read-only)
    min_subscribers: 0
    # simulated time without a valid command after which the robot is held, brakes-like [s]
    watchdog_timeout_s: 0.005
    # URDF of the simulated robot; '' = the package's urdf/lwr4plus.urdf (read-only)
    urdf_path: ''
    # URDF frame of the end effector: the frame the reaction moves, the observer's wrench is at and the
    # impedance targets; must be a frame of the URDF (read-only)
    ee_frame: 'lwr_flange'
    # URDF frame whose axes poses, wrenches and directions are given in; '' = the URDF's root link. It must be
    # the root link or a frame fixed to it with no offset (read-only)
    base_frame: ''
    # format of the torque command taken: 'joint_state' (sensor_msgs/JointState, read by name; lockstep
    # matches its stamp; without a valid one for watchdog_timeout_s the watchdog holds the arm) or
    # 'float64_multiarray' (std_msgs/Float64MultiArray, data in command_joints order, no stamp, as a
    # ros2_control effort forward_command_controller takes it; needs mode 'realtime': the newest command at
    # each tick, and like ros2_control the last command is applied for ever when commands stop, no watchdog
    # hold; a tick without a new command counts as missed and late, no latency is recorded) (read-only)
    command_format: 'joint_state'
    # topic of the torque command, e.g. /effort_controller/commands (a relative name is resolved in the node's
    # namespace) (read-only)
    command_topic: 'torque_command'
    # float64_multiarray: the joint of each entry of data, a permutation of the URDF's actuated joints; [] =
    # the URDF's order (a joint_state command is read by name) (read-only)
    command_joints: []
    # open the PyBullet GUI instead of running headless (read-only)
    gui: false
    # YAML list of obstacles in world axes [m, rad, kg]: {type: box, size, position, rpy, mass (0 = fixed),
    # friction}, {type: table, size: [x, y], height, position: [x, y]}, {type: floor, height} (read-only)
    obstacles: ''
    # YAML file with optional 'obstacles' and 'push_schedule' lists (same entries); '' = none (read-only)
    scenario_file: ''
    # YAML list of scripted pushes {start_s, end_s [s, sim time], link, force [N], torque [Nm]}, world axes,
    # at the link origin (read-only)
    push_schedule: ''
    # relative difference of the simulated robot's link masses, inertias and COMs from the URDF (seeded); 0 =
    # exact [1] (read-only)
    model_error: 0.0
    # residual link-side joint friction as a fraction of the Jubien 2014 Coulomb/viscous values; 0 = none,
    # 0.05 is representative of the LWR's torque loop [1] (read-only)
    friction_scale: 0.0
    # each joint's friction is the scaled Jubien value × (1 + friction_error·u), u uniform in [−1, 1] per
    # joint, seeded by 'seed': a controller's friction compensation from the same values is then off by up to
    # this fraction, as it would be on a real arm; 0 = exactly the scaled values [1] (read-only)
    friction_error: 0.0
    # std of Gaussian noise on the measured joint positions [rad]
    noise_q_std: 0.0
    # std of Gaussian noise on the measured joint velocities [rad/s]
    noise_dq_std: 0.0
    # std of Gaussian noise on the measured joint torques [Nm]
    noise_tau_std: 0.0
    # steps between a command's arrival and its effect [steps] (read-only)
    command_delay_steps: 0
    # seed of the model error, the noise and the faults (independent streams) (read-only)
    seed: 0
    # probability that a /joint_states sample is dropped [1]
    fault_drop_probability: 0.0
    # /joint_states carries the state of this many steps earlier [steps]
    fault_delay_steps: 0
    # simulated time at which the simulator stalls once; negative = never [s]
    fault_stall_at_s: -1.0
    # length of that stall (wall time) [ms]
    fault_stall_ms: 0.0
    # probability that a burst of corrupted /joint_states samples starts [1]
    fault_corrupt_probability: 0.0
    # corruption: 'nan' = one joint's values NaN, 'noise' = Gaussian noise of fault_corrupt_std
    fault_corrupt_kind: 'nan'
    # std of the 'noise' corruption [rad, rad/s, Nm]
    fault_corrupt_std: 0.1
    # length of a corruption burst [samples]
    fault_corrupt_burst_steps: 1
    # probability that a sample is held back and published after the next one [1]
    fault_reorder_probability: 0.0
    # simulated time at which the simulator stops stepping and holds its last published state, e.g. the end of
    # a study, so that stopping the nodes afterwards changes nothing; negative = never [s]
    pause_at_s: -1.0
    # SCHED_FIFO priority of the node's spin loop and its DDS threads (1-99; needs root or an rtprio limit),
    # so that the 1 kHz loop pre-empts everything else on the machine; the node is built and ended under the
    # default scheduling; 0 = default scheduling (read-only)
    realtime_priority: 0
    # while the node spins, hold Linux's CPU latency limit (PM QoS, /dev/cpu_dma_latency) at this value: 0
    # keeps idle CPUs polling instead of halting, so that every wake-up of the loop runs on a warm CPU;
    # machine-wide while held, released when the loop ends; costs power; needs write access to the device
    # (root), else refused with a log line; -1 = leave the limit alone [µs] (read-only)
    cpu_latency_us: -1
    # while the node spins, keep a busy process under SCHED_IDLE on each CPU, so that idle CPUs never halt and
    # every wake-up of the loop runs on a warm CPU, without root (what cpu_latency_us 0 does with it); a
    # poller gets a CPU only when nothing else wants it (a share of weight 3 against 1024) and a waking
    # process pre-empts it; every CPU shows 100 % busy and costs power while held; one node of a machine
    # asking is enough (read-only)
    idle_poll: false
    # rate of the /diagnostics status (wall time) [Hz] (read-only)
    diagnostics_rate_hz: 1.0

# Momentum observer (paper eq. 2): r ≈ τ_ext, and the flange wrench.
momentum_observer:
  ros__parameters:
    # observer gains K_o per joint: r follows τ_ext with time constant 1/K_o (20 ms at 50) [1/s]
    gains: [50.0, 50.0, 50.0, 50.0, 50.0, 50.0, 50.0]
    # nominal sample period; K_o·dt must be < 1 (the actual dt comes from the stamps) [s] (read-only)
    nominal_dt_s: 0.001
    # a gap between states longer than this re-seeds the observer: keep it at most the hardware's command
    # watchdog (lwr_sim watchdog_timeout_s, 5 ms), since in a longer gap the arm may have been braked and the
    # torque applied in the gap is unknown (integrating it as the last sample's torque gives a false residual)
    # [s]
    reseed_gap_s: 0.005
    # damping λ of the pseudo-inverse of Jᵀ for the flange wrench [m or rad, as J]
    wrench_damping: 0.01
    # when the observer takes several states at once (it was behind them), it integrates every one but
    # publishes the residuals and wrenches of only the newest this many of each run of 20 states, counting the
    # others as skipped, so that it catches up instead of staying behind by its queue's depth (1 s at 1 kHz);
    # only under the suite's own executor (WaitSetExecutor: it tells the observer where a batch ends), with
    # any other every residual is published; 0 = publish every residual (lockstep studies, whose bags must not
    # depend on the machine's load) [states] (read-only)
    max_residuals_per_batch: 0
    # the joint friction for the measured joint speed. Controller: added to the command, for a robot with
    # friction only (on a frictionless arm every compensation is an over-estimate that pushes along the
    # motion). Observer: counted as the arm's own loss, only where /joint_states effort is the drives' torque
    # before the friction; never with link-side joint torque sensors (the LWR's, lwr_sim's), which measure
    # after it (read-only)
    friction_compensation: false
    # the friction expected, as a fraction of the Jubien 2014 Coulomb and viscous values of the LWR (the share
    # its torque loop leaves on the link side); stay at or below the robot's true friction, since an over-
    # estimate feeds energy in (lwr_sim's hardware-like runs have 0.05 ± friction_error) [1] (read-only)
    friction_compensation_scale: 0.04
    # v_s of the Coulomb term Fs·tanh(q̇/v_s): zero at rest, the full Fs beyond a few v_s [rad/s] (read-only)
    friction_smoothing_speed: 0.02
    # URDF of the robot; '' = the package's urdf/lwr4plus.urdf (read-only)
    urdf_path: ''
    # URDF frame of the end effector: the frame the reaction moves, the observer's wrench is at and the
    # impedance targets; must be a frame of the URDF (read-only)
    ee_frame: 'lwr_flange'
    # URDF frame whose axes poses, wrenches and directions are given in; '' = the URDF's root link. It must be
    # the root link or a frame fixed to it with no offset (read-only)
    base_frame: ''
    # latched std_msgs/String topic to take the URDF from at start-up (robot_state_publisher's
    # '/robot_description'); '' = load urdf_path (read-only)
    robot_description_topic: ''
    # how long to wait at start-up for the URDF on robot_description_topic before giving up [s] (read-only)
    robot_description_timeout_s: 10.0
    # rate of the /diagnostics status (wall time) [Hz] (read-only)
    diagnostics_rate_hz: 2.0

# Collision monitor: |r_j| > r_limit,j → latched /collision/detected and one /collision/event.
collision_monitor:
  ros__parameters:
    # per-joint limits r_limit,j on |r_j| (the paper's 9, 9, 4, 4, 1.5, 1.5, 1.5) [Nm]
    thresholds: [9.0, 9.0, 4.0, 4.0, 1.5, 1.5, 1.5]
    # consecutive samples a joint must stay over its limit before a collision is declared
    debounce_samples: 1
    # ~/propose_thresholds: factor × max |r_j| of the collision-free run [1]
    proposal_factor: 3.0
    # smallest threshold the proposal gives [Nm]
    proposal_minimum: 0.1
    # URDF of the robot; '' = the package's urdf/lwr4plus.urdf (read-only)
    urdf_path: ''
    # URDF frame of the end effector: the frame the reaction moves, the observer's wrench is at and the
    # impedance targets; must be a frame of the URDF (read-only)
    ee_frame: 'lwr_flange'
    # URDF frame whose axes poses, wrenches and directions are given in; '' = the URDF's root link. It must be
    # the root link or a frame fixed to it with no offset (read-only)
    base_frame: ''
    # latched std_msgs/String topic to take the URDF from at start-up (robot_state_publisher's
    # '/robot_description'); '' = load urdf_path (read-only)
    robot_description_topic: ''
    # how long to wait at start-up for the URDF on robot_description_topic before giving up [s] (read-only)
    robot_description_timeout_s: 10.0
    # rate of the /diagnostics status (wall time) [Hz] (read-only)
    diagnostics_rate_hz: 2.0

# Switching reaction controller: hold / impedance → reaction → post-reaction.
reaction_controller:
  ros__parameters:
    # URDF of the robot; '' = the package's urdf/lwr4plus.urdf (read-only)
    urdf_path: ''
    # URDF frame of the end effector: the frame the reaction moves, the observer's wrench is at and the
    # impedance targets; must be a frame of the URDF (read-only)
    ee_frame: 'lwr_flange'
    # URDF frame whose axes poses, wrenches and directions are given in; '' = the URDF's root link. It must be
    # the root link or a frame fixed to it with no offset (read-only)
    base_frame: ''
    # latched std_msgs/String topic to take the URDF from at start-up (robot_state_publisher's
    # '/robot_description'); '' = load urdf_path (read-only)
    robot_description_topic: ''
    # how long to wait at start-up for the URDF on robot_description_topic before giving up [s] (read-only)
    robot_description_timeout_s: 10.0
    # configure and activate the lifecycle node at start (as a plain node); false: it waits unconfigured for
    # ~/change_state (configure, then activate) (read-only)
    autostart: true
    # format of the torque command: 'joint_state' (sensor_msgs/JointState, names and effort, stamped with the
    # state it answers; in FAULT nothing is published, so the hardware's watchdog holds the arm) or
    # 'float64_multiarray' (std_msgs/Float64MultiArray, data = the torques in command_joints order, no stamp:
    # the commands of a ros2_control effort forward_command_controller, which applies the last one for ever;
    # so on entering FAULT one zero-torque command, a float in the hardware's gravity compensation, is
    # published before falling silent) (read-only)
    command_format: 'joint_state'
    # topic of the torque command, e.g. /effort_controller/commands (a relative name is resolved in the node's
    # namespace) (read-only)
    command_topic: 'torque_command'
    # order of the joints in the command, a permutation of the URDF's actuated joints; [] = the URDF's order
    # (read-only)
    command_joints: []
    # whether the hardware adds g(q) to the command itself (the LWR's FRI, Franka); false: the controller adds
    # it (a Gazebo or MuJoCo ros2_control robot), and its safe command on FAULT in float64_multiarray is g(q)
    # of the last state instead of zero. The observer needs no such setting: it reads the total joint torque
    # (read-only)
    hardware_gravity_compensation: true
    # the joint friction for the measured joint speed. Controller: added to the command, for a robot with
    # friction only (on a frictionless arm every compensation is an over-estimate that pushes along the
    # motion). Observer: counted as the arm's own loss, only where /joint_states effort is the drives' torque
    # before the friction; never with link-side joint torque sensors (the LWR's, lwr_sim's), which measure
    # after it (read-only)
    friction_compensation: false
    # the friction expected, as a fraction of the Jubien 2014 Coulomb and viscous values of the LWR (the share
    # its torque loop leaves on the link side); stay at or below the robot's true friction, since an over-
    # estimate feeds energy in (lwr_sim's hardware-like runs have 0.05 ± friction_error) [1] (read-only)
    friction_compensation_scale: 0.04
    # v_s of the Coulomb term Fs·tanh(q̇/v_s): zero at rest, the full Fs beyond a few v_s [rad/s] (read-only)
    friction_smoothing_speed: 0.02
    # reaction law (takes effect at the next reaction)
    strategy: 'projected'
    # initial (largest) desired acceleration a_des,0 along the direction [m/s²]
    a_des0: 30.0
    # reaction direction in direction_frame axes; [0, 0, 0] = not set (then away from the estimated contact
    # force)
    direction: [0.0, 0.0, 0.0]
    # URDF frame of the direction parameter, taken at the switch ('' = ee_frame: x at the end effector; the
    # base_frame: the base's axes); must be a frame of the URDF
    direction_frame: ''
    # distance to retreat along the direction before coming to rest [m]
    retreat_distance: 0.2
    # a_des profile: 'retreat' (a_des0 first, then a braking curve to rest at retreat_distance under the speed
    # cap max_speed), 'linear' (a_des falls linearly with the travel from a_des0 to 0 at retreat_distance),
    # 'pulse' (a_des0 for pulse_duration_s, then 0); after linear and pulse the arm is brought to rest as
    # after any reaction
    profile: 'retreat'
    # length of the 'pulse' profile (time of the state stamps) [s]
    pulse_duration_s: 0.05
    # speed cap of the retreat along the direction [m/s]
    max_speed: 0.4
    # deceleration of the retreat's braking curve [m/s²]
    braking: 5.0
    # if > 0: scale a_des0 at the switch so the largest |τ_j|/τ_max,j reaches this fraction (paper Sec. III);
    # 0 = use a_des0 [1]
    torque_fraction: 0.0
    # reflex gains K_reflex per joint (eq. 10, τ = K_reflex r) [1]
    k_reflex: [4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0]
    # longest reaction; the length of a reflex, stop or zero_gravity reaction (time of the state stamps) [s]
    reaction_timeout_s: 3.0
    # after the reaction: 'hold' the final pose or 'zero_gravity'
    post_reaction: 'hold'
    # projected_exact: frequency of the feedback on the drift of the five constrained directions [Hz]
    drift_frequency_hz: 15.0
    # projected_exact: damping ratio of that feedback [1]
    drift_damping_ratio: 1.0
    # projected_exact: damping rate of the null-space motion [1/s]
    nullspace_damping: 20.0
    # stop: closed-loop frequency of the hold [Hz]
    stop_frequency_hz: 8.0
    # start a reaction on a rising edge of /collision/detected
    trigger_on_collision: true
    # scripted trigger: start a reaction at the first state stamped at or after this time (once; the paper's
    # 'triggered automatically at t = 0.1 s'); negative = off [s]
    trigger_at_s: -1.0
    # before a reaction: 'hold' (PD+ at the configuration) or 'impedance' (Cartesian impedance of the flange);
    # applies at start and after ~/reset
    initial_mode: 'hold'
    # PD+ hold (before and after a reaction): closed-loop frequency, gains scaled by M(q) [Hz]
    hold_frequency_hz: 5.0
    # PD+ hold: damping ratio [1]
    hold_damping_ratio: 1.0
    # Cartesian stiffness along x, y, z [N/m]
    impedance_translational_stiffness: [800.0, 800.0, 800.0]
    # rotational stiffness about x, y, z [Nm/rad]
    impedance_rotational_stiffness: [10.0, 10.0, 10.0]
    # Cartesian damping ratio (factorisation design) [1]
    impedance_damping_ratio: 0.9
    # null-space hold frequency [Hz]
    impedance_nullspace_frequency_hz: 2.0
    # scripted motion: velocity of the impedance set-point from the start pose, base axes (the run's start:
    # not a run-time setting) [m/s] (read-only)
    trajectory_velocity: [0.0, 0.0, 0.0]
    # scripted motion: start (time of the state stamps) [s] (read-only)
    trajectory_start_s: 0.0
    # scripted motion: duration; 0 = no scripted motion [s] (read-only)
    trajectory_duration_s: 0.0
    # largest torque change [Nm/s]
    rate_limit: 50000.0
    # commands stay within this fraction of the URDF effort limits [1]
    limit_fraction: 1.0
    # a reaction ends, and the arm is held, when a joint speed exceeds this fraction of its URDF limit (before
    # the hardware's own speed monitoring stops it); 0 = off [1]
    speed_guard_fraction: 1.1
    # a joint state more than this far outside the URDF position limits is implausible: rejected, counted
    # [rad]
    plausible_position_margin: 0.2
    # a joint state faster than this factor × the URDF speed limits is implausible: rejected, counted [1]
    plausible_speed_factor: 3.0
    # FAULT after this long without a valid joint state, once the states' stamps have advanced (wall time) [s]
    state_timeout_s: 0.5
    # FAULT after this long without a valid joint state while the source has not started (every state so far
    # has one stamp, e.g. lwr_sim re-publishing its first state while it waits for its readers); the larger of
    # this and state_timeout_s applies (wall time) [s]
    startup_state_timeout_s: 3.0
    # FAULT when, once the observer was seen, its residuals lag the states without progress for this long
    # (wall time) [s]
    observer_timeout_s: 0.5
    # FAULT when a residual comes more than this long after its state, although the residuals progress (wall
    # time, both as this node took them; 0 = off: with the priority option a normal-priority observer fell 0.5
    # s behind within the first second of a real-time run on a 2-core machine, and its delay is in the status)
    # [s]
    observer_max_delay_s: 0.0
    # FAULT when the observer's residuals stop
    require_observer: true
    # FAULT when the collision monitor's liveliness is lost, once it has stayed lost for 0.15 s of supervision
    # checks that were not stalls of this process
    require_monitor: true
    # SCHED_FIFO priority of the node's spin loop and its DDS threads (1-99; needs root or an rtprio limit),
    # so that the 1 kHz loop pre-empts everything else on the machine; the node is built and ended under the
    # default scheduling; 0 = default scheduling (read-only)
    realtime_priority: 0
    # while the node spins, hold Linux's CPU latency limit (PM QoS, /dev/cpu_dma_latency) at this value: 0
    # keeps idle CPUs polling instead of halting, so that every wake-up of the loop runs on a warm CPU;
    # machine-wide while held, released when the loop ends; costs power; needs write access to the device
    # (root), else refused with a log line; -1 = leave the limit alone [µs] (read-only)
    cpu_latency_us: -1
    # while the node spins, keep a busy process under SCHED_IDLE on each CPU, so that idle CPUs never halt and
    # every wake-up of the loop runs on a warm CPU, without root (what cpu_latency_us 0 does with it); a
    # poller gets a CPU only when nothing else wants it (a share of weight 3 against 1024) and a waking
    # process pre-empts it; every CPU shows 100 % busy and costs power while held; one node of a machine
    # asking is enough (read-only)
    idle_poll: false
    # rate of the /diagnostics status (wall time) [Hz] (read-only)
    diagnostics_rate_hz: 2.0

# rosbag2 recorder (MCAP storage, raw serialized subscriptions).
bag_recorder:
  ros__parameters:
    # bag directory to create (relative to the working directory); empty = bags/dcreact_<UTC time>. Must not
    # exist or be empty: bags are never overwritten (read-only)
    output: ''
    # topics to record (names before remapping) (read-only)
    topics: ['/joint_states', '/torque_command', '/observer/external_torque', '/observer/external_wrench', '/collision/detected', '/collision/event', '/reaction/trigger', '/reaction/direction', '/reaction/active', '/impedance/target', '/controller/state', '/sim/apply_wrench', '/sim/external_torque', '/sim/contact_force', '/clock', '/diagnostics']
    # message types of requested topics outside the suite, as 'TOPIC=pkg/msg/Type' (empty entries ignored);
    # topics without one take their type from the ROS graph (read-only)
    types: ['']
    # also record every topic that appears later (type from the graph) (read-only)
    discover_topics: false
    # topics that discover_topics never records (read-only)
    exclude_topics: ['/rosout', '/parameter_events']
    # period of the graph scan: topics still without a type, discovered topics, QoS re-matching [s] (read-
    # only)
    discovery_period_s: 0.5
    # KEEP_LAST depth of every subscription: what DDS buffers while the recorder is busy [messages] (read-
    # only)
    queue_depth: 2000
    # 0 = take each message when it arrives (a wake-up of the process per message); >= 0.001 = take everything
    # queued on every subscription once per period (one wake-up for all topics: half the recorder's CPU in the
    # suite at 1 kHz, measured). The subscriptions' history (queue_depth) must hold a period of the busiest
    # topic; the receive times in the bag are DDS's, unchanged [s] (read-only)
    take_period_s: 0.005
    # MCAP chunk size, uncompressed [bytes] (read-only)
    chunk_size_bytes: 786432
    # a chunk is written at the latest this long after its first message: the most a SIGKILL loses [s] (read-
    # only)
    max_chunk_interval_s: 0.5
    # start a new MCAP file at this size; 0 = never split, else >= 16384 [bytes] (read-only)
    max_bag_size_bytes: 0
    # start a new MCAP file after this much receive time per file; 0 = never split [s] (read-only)
    max_bag_duration_s: 0.0
    # MCAP chunk compression (read-only)
    compression: 'zstd'
    # rate of the /diagnostics status (wall time) [Hz] (read-only)
    diagnostics_rate_hz: 2.0
