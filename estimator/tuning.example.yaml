# Example tuning file for rigsync-estimator (--config): every key is optional. The values shown (commented
# out) are the defaults of platform: handheld; the rig file's platform: trolley sets nhc enabled with
# sigma_m_s 0.05 at rate_hz 1.0, zupt_vertical sigma_m_s 0.1 at rate_hz 1.0,
# imu.gap_accel_m_s2 0.3, imu.gap_rate_deg_s 10.0. A key set here wins over the platform's preset.
# imu:                                  # twice the DMU-11 class's typical figures (assumptions, not datasheet values)
#   rate_hz: 200.0
#   arw_deg_sqrt_h: 0.8                 # angle random walk
#   vrw_m_s_sqrt_h: 0.1                 # velocity random walk
#   gyro_bias_instability_deg_h: 20.0   # first-order Gauss-Markov sigma ...
#   gyro_bias_tau_s: 300.0              # ... and correlation time
#   accel_bias_instability_mg: 0.1
#   accel_bias_tau_s: 300.0
#   gyro_bias_turn_on_deg_h: 400.0      # initial 1-sigma (reduced by the still window at start)
#   accel_bias_turn_on_mg: 6.0
#   scale_turn_on_ppm: 500.0            # initial 1-sigma of the scale factors when estimated
#   pos_rw_m_sqrt_s: 0.001              # unmodelled second-order terms
#   max_gap_s: 0.5                      # lost samples up to this are unknown motion; longer: a clean restart
#   gap_accel_m_s2: 1.5                 # what the platform can do in a gap: white acceleration ...
#   gap_rate_deg_s: 30.0                # ... and rate
#   max_jump_s: 60.0                    # a stamp further ahead (or not ahead) is rejected; persistent: restart
# state:
#   accel_scale: false                  # the study's full model adds the scale factors
#   gyro_scale: false
#   cam_misalign: false                 # camera-IMU misalignment (attitude fixes only)
#   cam_misalign_sigma_deg: 1.0
# start:
#   still_window_s: 2.0
#   still_accel_std_m_s2: 0.05
#   still_gyro_std_rad_s: 0.01
#   gyro_bias_from_still: true
#   init_vel_sigma_m_s: 0.5
#   init_tilt_sigma_deg: 2.0
#   init_heading_sigma_deg: 3.0
#   init_heading_sigma_unknown_deg: 30.0  # one filter (heading_hypotheses: 1)
#   heading_hypotheses: 12              # no usable start heading: a bank of filters over the full circle
#   heading_bank_above_deg: 10.0        # ... when the start's heading 1-sigma exceeds this
# camera:
#   enabled: true
#   use_attitude: false                 # full pose fixes
#   lever_arm: true                     # the front-end's lever move's second-order error (README)
#   pos_sigma_scale: 1.0                # each fix's stated position sigma times this
#   pos_sigma_floor_m: 0.003
#   att_sigma_deg: 1.0
#   gate_chi2: 16.27                    # 3 dof, 99.9 %
#   att_gate_chi2: 16.27
#   median_window: 0                    # the study's median window (fixes); 0 = off
#   median_max_dev_m: 0.5
#   reset_after_rejections: 3
#   reset_min_s: 1.5
#   max_latency_s: 0.5
# zupt_vertical:
#   enabled: true
#   sigma_m_s: 0.25
#   rate_hz: 10.0
#   gate_chi2: 0.0
# zupt_full:
#   enabled: true
#   window: 20
#   threshold: 50.0                     # the statistic is ~6 at rest, > 1000 in motion
#   accel_sigma_m_s2: 0.01
#   gyro_sigma_rad_s: 0.002
#   vel_sigma_m_s: 0.01
#   rate_sigma_rad_s: 0.0               # 0: 1.5 x imu.arw_deg_sqrt_h over the window
#   rate_hz: 10.0
#   gate_chi2: 22.46
#   position_hold: true                 # still (an accepted update): the position is not integrated until the
#   hold_pos_rw_m_sqrt_s: 0.00005       # next due step or a sample's own statistic above release_threshold;
#   release_threshold: 250.0            # the held position's noise meanwhile
#   veto_creep_m_s: 0.3                 # fixes that disagree with a still spell end it (a glide or a creep is
#   veto_s: 5.0                         # still to the detector): covariance grown, no full ZUPT for veto_s
#   max_vel_sigma_m_s: 0.1              # after a reset or veto: no full ZUPT until the fixes know the velocity
#   drift_accel_m_s2: 0.05              # a smooth acceleration (the window's mean specific force drifting from
#                                       # where the still run began) is motion
# nhc:                                  # trolley: no sideways or vertical body velocity
#   enabled: false
#   sigma_m_s: 0.03
#   rate_hz: 20.0
#   gate_chi2: 0.0
# ins:
#   heading: false
#   attitude: false
#   sigma_floor_deg: 0.05
#   gate_chi2: 16.27
# output:
#   tolerance_m: 0.25                   # reliable: reliable_drms x DRMS within it, the heading's 2-sigma within
#   reliable_drms: 3.0                  # heading_tolerance_deg, the mean NIS of the last nis_window fixes inside
#   heading_tolerance_deg: 10.0         # its 99 % bound, fewer than gated_in_a_row fixes rejected in a row
#   nis_window: 10
#   gated_in_a_row: 2
#   camera_aiding_hold_s: 1.0
