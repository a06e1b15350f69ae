# The expert (expert.yaml, kept as the committed studies ran it) with the eye-hand coordination of
# issue 13: the eyes lead the hand to the cube and, during the final alignment, move between the
# gripper and the cube.
name: expert_eyehand
perception:
  depth_bias: -0.12           # fraction; assumed: practice with visual feedback of the gripper
                              # halves the VR compression of -0.26 (Renner et al. 2013)
  depth_noise: 0.015          # fraction of the viewing distance: about 1 px of disparity
  depth_noise_persistence: 0.8
  lateral_noise_deg: 0.10     # deg, about 2 px on a Quest Pro (assumed)
reach:
  fitts_intercept: 0.15       # s (assumed)
  fitts_slope: 0.15           # s/bit (assumed)
  extent_error: 0.05          # fraction of the movement (Gordon et al. 1994: extent > direction)
  direction_error_deg: 2.0    # deg
  correction_threshold: 0.006 # m, perceived horizontal misalignment
  max_corrections: 3
  correction_pause: 0.20      # s
  pre_grasp_height: 0.08      # m above the table
hand:
  comfortable_range: 0.32     # m
  reclutch_backoff: 0.7       # uses most of the range on each stroke
  clutch_toggle_time: 0.12    # s
  tremor_rms: 8.0e-5          # m per axis, 8-12 Hz (Riviere et al. 1997: 50-200 um)
  drift_rms: 8.0e-4           # m per axis, below 2 Hz
timing:
  reaction_time: 0.30         # s (Woods et al. 2015: simple RT about 230 ms, + hand after saccade)
  verification_time: 0.50     # s (Land et al. 1999: fixation about 0.56 s before the action)
gaze:
  gripper_glance_probability: 0.05  # experts almost never look at the tool (Johansson 2001)
  alignment_glance_probability: 0.40  # fewer checks, the eyes mostly on the cube (assumed)
  glance_duration: 0.25       # s
