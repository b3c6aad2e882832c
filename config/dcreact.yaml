# Default parameters of the dcreact_ros nodes (standard ros__parameters form, one block per node).

# PyBullet fake of the KUKA LWR IV+ in FRI joint-torque mode (sim_bridge/node.py documents every parameter).
lwr_sim:
  ros__parameters:
    mode: lockstep              # lockstep (deterministic) | realtime
    rate_hz: 1000.0             # [Hz], the time step is 1/rate_hz
    q0: [-0.44, 0.9, 0.68, -1.1, 0.2, -0.4, 1.6]   # [rad], the paper's q0 of Sec. IV
    gravity_compensation: true  # the hardware adds g(q) to /torque_command, as FRI does
    command_timeout_s: 0.1      # lockstep: wall time to wait for a step's command [s]
    velocity_stop_factor: 1.2   # safety stop above 1.2 × the joint speed limits (0 = off)
    min_subscribers: 0          # wait for this many /joint_states readers before starting (e.g. a recorder)
    watchdog_timeout_s: 0.005   # simulated time without a valid command before the brakes-like hold [s]
    pause_at_s: -1.0            # stop stepping at this simulated time and hold the last state [s]; negative = never
    urdf_path: ''               # '' = the package's urdf/lwr4plus.urdf
    gui: false
    obstacles: ''               # YAML list, e.g. "[{type: box, size: [0.2, 0.3, 0.3], position: [-0.9, 0.07, 0.46], mass: 0.3}]"
    scenario_file: ''           # YAML file with 'obstacles' and 'push_schedule'
    push_schedule: ''           # YAML list of {start_s, end_s, link, force, torque}
    # Hardware imperfections, off by default (seeded):
    model_error: 0.0            # relative inertial error of the simulated robot vs the URDF
    friction_scale: 0.0         # fraction of the Jubien friction left on the link side; 0.05 is representative
    noise_q_std: 0.0            # [rad]
    noise_dq_std: 0.0           # [rad/s]
    noise_tau_std: 0.0          # [Nm]
    command_delay_steps: 0
    seed: 0
    # Fault injection on /joint_states, off by default:
    fault_drop_probability: 0.0
    fault_delay_steps: 0
    fault_stall_at_s: -1.0      # [s] of simulated time; negative = never
    fault_stall_ms: 0.0
    fault_corrupt_probability: 0.0
    fault_corrupt_kind: 'nan'   # 'nan' | 'noise'
    fault_corrupt_std: 0.1
    fault_corrupt_burst_steps: 1
    fault_reorder_probability: 0.0
    realtime_priority: 0        # SCHED_FIFO priority of its threads (needs root); 0 = default scheduling
    diagnostics_rate_hz: 1.0    # [Hz, wall time]

# Momentum observer (paper eq. 2): r ≈ τ_ext, and the flange wrench.
momentum_observer:
  ros__parameters:
    gains: [50.0, 50.0, 50.0, 50.0, 50.0, 50.0, 50.0]   # K_o [1/s]: r follows τ_ext with time constant 20 ms
    nominal_dt_s: 0.001         # [s]; K_o·dt must be < 1
    reseed_gap_s: 0.005         # a longer gap between states re-seeds the observer [s] (≤ lwr_sim's watchdog)
    wrench_damping: 0.01        # λ of the damped pseudo-inverse of Jᵀ
    urdf_path: ''
    diagnostics_rate_hz: 2.0

# Collision monitor: |r_j| > r_limit,j → latched /collision/detected and one /collision/event.
collision_monitor:
  ros__parameters:
    thresholds: [9.0, 9.0, 4.0, 4.0, 1.5, 1.5, 1.5]    # [Nm], the paper's τ_limit (Sec. V)
    debounce_samples: 1         # consecutive samples over the limit
    proposal_factor: 3.0        # ~/propose_thresholds: factor × collision-free max |r_j|
    proposal_minimum: 0.1       # [Nm]
    diagnostics_rate_hz: 2.0

# Switching reaction controller: hold / impedance → reaction → post-reaction.
reaction_controller:
  ros__parameters:
    urdf_path: ''
    strategy: projected         # projected | unprojected | reflex | zero_gravity | stop | projected_exact
    a_des0: 30.0                # a_des,0 [m/s²] (paper Sec. IV)
    direction: [0.0, 0.0, 0.0]  # in direction_frame axes; [0, 0, 0] = away from the estimated contact force
    direction_frame: lwr_flange # lwr_flange = "x at the end effector", lwr_link_0 = base
    retreat_distance: 0.2       # [m]
    max_speed: 0.4              # [m/s] along the direction
    braking: 5.0                # [m/s²] braking curve of the retreat
    torque_fraction: 0.0        # > 0: scale a_des0 to this fraction of the torque limits
    k_reflex: [4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0]      # K_reflex (paper Exp. 2)
    reaction_timeout_s: 3.0     # [s]
    post_reaction: hold         # hold | zero_gravity
    drift_frequency_hz: 15.0    # projected_exact drift feedback [Hz]
    drift_damping_ratio: 1.0
    nullspace_damping: 20.0     # projected_exact null-space damping [1/s]
    stop_frequency_hz: 8.0      # stop: hold frequency [Hz]
    trigger_on_collision: true
    trigger_at_s: -1.0          # scripted trigger time [s]; negative = off
    initial_mode: hold          # hold | impedance
    hold_frequency_hz: 5.0      # PD+ hold, gains scaled by M(q) [Hz]
    hold_damping_ratio: 1.0
    impedance_translational_stiffness: [800.0, 800.0, 800.0]   # [N/m]
    impedance_rotational_stiffness: [10.0, 10.0, 10.0]         # [Nm/rad]
    impedance_damping_ratio: 0.9
    impedance_nullspace_frequency_hz: 2.0
    trajectory_velocity: [0.0, 0.0, 0.0]   # scripted motion of the impedance set-point [m/s], base axes
    trajectory_start_s: 0.0     # [s]
    trajectory_duration_s: 0.0  # [s]; 0 = none
    rate_limit: 50000.0         # [Nm/s]
    limit_fraction: 1.0         # of the URDF effort limits
    speed_guard_fraction: 1.1   # a reaction ends (hold) above this fraction of the joint speed limits; 0 = off
    plausible_position_margin: 0.2  # states further outside the joint limits are rejected [rad]
    plausible_speed_factor: 3.0 # states faster than this × the speed limits are rejected
    state_timeout_s: 0.5        # FAULT without valid states [s, wall]
    startup_state_timeout_s: 3.0  # ... while every state so far has one stamp (source not started) [s, wall]
    observer_timeout_s: 0.5     # FAULT without residuals, once seen [s, wall]
    require_observer: true
    require_monitor: true
    realtime_priority: 0        # SCHED_FIFO priority of its threads (needs root); 0 = default scheduling
    diagnostics_rate_hz: 2.0

# rosbag2 recorder (MCAP storage, raw serialized subscriptions).
bag_recorder:
  ros__parameters:
    output: ''                  # bag directory; '' = bags/dcreact_<UTC time>; never overwritten
    discover_topics: false      # also record topics that appear later
    queue_depth: 2000           # KEEP_LAST depth of every subscription [messages]
    chunk_size_bytes: 786432    # MCAP chunk size [bytes]
    max_chunk_interval_s: 0.5   # a chunk is on disk at most this long after its first message [s]
    max_bag_size_bytes: 0       # split at this size [bytes]; 0 = never
    max_bag_duration_s: 0.0     # split after this long [s]; 0 = never
    compression: zstd           # zstd | lz4 | none
