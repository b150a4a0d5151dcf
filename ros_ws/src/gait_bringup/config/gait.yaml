# Parameters of the five gait nodes, ROS 2 parameter-file format (one section per node name).
# Used by `ros2 launch gait_bringup gait.launch.py` (params_file) and `gait-sim run --config`.
# Values are the node classes' PARAMETERS defaults (tests/gait_bringup checks they stay equal);
# regenerate with `python -m gait_sim.params > ros_ws/src/gait_bringup/config/gait.yaml`,
# or copy the file to change values. Types are ROS 2's: doubles need a decimal point (70.0).
# Units: SI (kg, m, s, rad, N·m, Hz); dotted names (subject.mass_kg) nest as YAML maps.
mocap_playback:
  ros__parameters:
    mocap_file: ''
    steps: 2
    first_step: 0
    rate_hz: 0.0
    unit: ''
    publish_markers: true
    phases: double-support
    double_support:
      landing: braced
    subject:
      mass_kg: 70.0
      height_m: 1.78
    model:
      parameter_set: de_leva
      thigh_length_m: 0.0
      shin_length_m: 0.0
      passive_moments: none
      passive_damping_nms: 0.0
      foot_length_m: 0.0
      toe_reach_fraction: 0.77
      ankle_height_m: 0.0
      heel_rocker_pitch_deg: 10.0   # double support: stance foot toe-up at heel strike (deg), rolls flat by the end of the toe contact; 0 = off, the pinned ankle (docs/speeds.md, sessions 8-10)
      heel_rocker_profile: quadratic   # the roll: quadratic (lands rolling) or smoothstep (no rate at the strike)
      heel_rocker_max_rate_deg_s: 0.0   # experimental (docs/speeds.md, session 11): the roll's largest pitch rate (deg/s), a shorter double support lands flatter; 0 = no limit
      heel_slide_m: 0.03   # double support: the stance ankle's forward travel from the heel strike to foot flat (m), leave one subject and one pace out (docs/speeds.md, session 13); 0 = none
    mpc:
      double_support:
        toe_off_lead_s: 0.06   # the toe-off lead (s): the quadratic roll's window of the landing plans
        toe_off_lead_fraction: 0.0   # plus this fraction of each double support (heel strike to toe off); 0 = a fixed lead
reference:
  ros__parameters:
    subject:
      mass_kg: 70.0
      height_m: 1.78
    model:
      parameter_set: de_leva
      thigh_length_m: 0.0
      shin_length_m: 0.0
      passive_moments: none
      passive_damping_nms: 0.0
    rate_hz: 100.0
    phases: double-support
    mpc:
      double_support:
        toe_off_lead_s: 0.06
        toe_off_lead_fraction: 0.0
mpc:
  ros__parameters:
    subject:
      mass_kg: 70.0
      height_m: 1.78
    model:
      parameter_set: de_leva
      thigh_length_m: 0.0
      shin_length_m: 0.0
      passive_moments: none
      passive_damping_nms: 0.0
      foot_length_m: 0.0
      toe_reach_fraction: 0.77
      ankle_height_m: 0.0
      heel_rocker_pitch_deg: 10.0   # double support: stance foot toe-up at heel strike (deg), rolls flat by the end of the toe contact; 0 = off, the pinned ankle (docs/speeds.md, sessions 8-10)
      heel_rocker_profile: quadratic   # the roll: quadratic (lands rolling) or smoothstep (no rate at the strike)
      heel_rocker_max_rate_deg_s: 0.0   # experimental (docs/speeds.md, session 11): the roll's largest pitch rate (deg/s), a shorter double support lands flatter; 0 = no limit
      heel_slide_m: 0.03   # double support: the stance ankle's forward travel from the heel strike to foot flat (m), leave one subject and one pace out (docs/speeds.md, session 13); 0 = none
    mpc:
      rate_hz: 100.0
      solver: rti
      knots: 12
      rti:
        max_steps: 8
      max_iter: 100
      tol: 0.0001
      deadline_s: 0.0
      solve_budget_s: 0.0
      warm_start: primal
      presolve: true
      warm_mu_init: 0.001
      jit: true
      weights:
        effort: 0.3
        torque_rate: 0.3
        terminal_angle: 10000.0
        terminal_rate: 10.0
        tracking: 30.0
      tracking:
        coordinates: psi
        reference: linear
      landing: next_step
      bounds:
        hip_flexion_nm: 150.0
        hip_extension_nm: 200.0
        knee_extension_nm: 200.0
        knee_flexion_nm: 130.0
        ankle_plantarflexion_nm: 180.0
        ankle_dorsiflexion_nm: 50.0
      range:
        knee_flexion_min_rad: 0.0
        knee_flexion_max_rad: 2.4
        hip_flexion_min_rad: -0.6
        hip_flexion_max_rad: 2.1
        tolerance_rad: 0.02
      clearance:
        height_m: 0.1
        start_fraction: 0.15
        end_fraction: 0.85
        toe_off_hold: true
        tolerance_m: 0.005
      double_support:
        friction: 0.8
        heel_tolerance_m: 0.005
        stance_unilateral: true
        target: next_step
        regularisation: 0.0001
        tracking_weight: 3000.0
        tracking_coordinates: psi,alpha1
        swing_tracking_weight: 600.0   # leave one subject out over every shared walk (docs/speeds.md session 16)
        swing_fraction: 0.725   # the swing thigh reaches its landing angle at this fraction of the step (leave one subject out, docs/speeds.md session 18)
        stance_delay: 0.2
        trunk_tracking_weight: 1000.0
        torque_rate_weight: 0.45   # this mode's torque-rate weight (leave one subject out, docs/speeds.md session 12); 0 = mpc.weights.torque_rate
        acceleration_weight: 0.0015   # hips' and knees' angular accelerations in the cost (smoothness) for a 0.55 s step (leave one subject out, docs/speeds.md session 16); 0 = none
        acceleration_duration_exponent: 4.0   # the smoothness weight x (step / 0.55 s)^k: slow steps smoother (3 = the same cost for the same shape in the step's own time); 0 = the same weight on every step
        clearance_m: 0.12   # swing-ankle lift mid-swing (m): leave one subject out over every shared walk, the swing knee within 10° (docs/speeds.md session 17; 0.115 before)
        clearance_span: contact_end   # experimental (docs/speeds.md, session 9): contact_end or step
        clearance_point: ankle   # experimental: ankle or toe (a foot held swing_foot_angle_deg)
        swing_foot_angle_deg: 10.0
        clearance_duration_exponent: 0.0   # experimental: lift x (0.55 s / step)^p; 0 = off
        toe_off_lead_s: 0.06
        toe_off_lead_fraction: 0.0
        rti_max_steps: 4   # this mode's Gauss-Newton steps per control step at most
        rti_step_tol: 0.0
        toe_off_restart: true
    mode: predictive
    phases: double-support
    double_support:
      reference: fd
    timing: lockstep
    diagnostics:
      period_s: 1.0   # /diagnostics status: on a change, else once a period (s; 0 = every tick)
plant:
  ros__parameters:
    subject:
      mass_kg: 70.0
      height_m: 1.78
    model:
      parameter_set: de_leva
      thigh_length_m: 0.0
      shin_length_m: 0.0
      passive_moments: none
      passive_damping_nms: 0.0
      foot_length_m: 0.0
      toe_reach_fraction: 0.77
      ankle_height_m: 0.0
      heel_rocker_pitch_deg: 10.0   # double support: stance foot toe-up at heel strike (deg), rolls flat by the end of the toe contact; 0 = off, the pinned ankle (docs/speeds.md, sessions 8-10)
      heel_rocker_profile: quadratic   # the roll: quadratic (lands rolling) or smoothstep (no rate at the strike)
      heel_rocker_max_rate_deg_s: 0.0   # experimental (docs/speeds.md, session 11): the roll's largest pitch rate (deg/s), a shorter double support lands flatter; 0 = no limit
      heel_slide_m: 0.03   # double support: the stance ankle's forward travel from the heel strike to foot flat (m), leave one subject and one pace out (docs/speeds.md, session 13); 0 = none
    plant:
      rate_hz: 100.0
      internal_rate_hz: 1000.0
      impact: relabel
      integrator: rk4
      ground_tolerance_m: 0.005
      fall:
        max_segment_angle_rad: 2.0
        min_hip_height_fraction: 0.5
    phases: double-support
    mpc:
      double_support:
        toe_off_lead_s: 0.06
        toe_off_lead_fraction: 0.0
    timing: lockstep
    clock:
      deadline_s: 5.0
      await_nodes: mocap_playback,reference,mpc,recorder
    diagnostics:
      period_s: 1.0   # /diagnostics status: on a change, else once a period (s; 0 = every tick)
recorder:
  ros__parameters:
    output_dir: bag
    chunk_size: 262144
    metadata_json: ''
    end_grace_s: 0.5
