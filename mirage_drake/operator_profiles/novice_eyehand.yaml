# The novice (novice.yaml, kept as the committed studies ran it) with the eye-hand coordination of
# issue 13: the eyes lead the hand to the cube and, during the final alignment, move between the
# gripper and the cube.
name: novice_eyehand
perception:
  depth_bias: -0.26           # fraction: VR distances judged at about 74% (Renner et al. 2013)
  depth_noise: 0.030          # fraction of the viewing distance: about 2 px of disparity
  depth_noise_persistence: 0.8
  lateral_noise_deg: 0.20     # deg, about 4-5 px on a Quest Pro (assumed)
reach:
  fitts_intercept: 0.25       # s (assumed; VR reaches are slower, Spitzley et al.)
  fitts_slope: 0.22           # s/bit (assumed)
  extent_error: 0.09          # fraction of the movement (Gordon et al. 1994: extent > direction)
  direction_error_deg: 3.5    # deg
  correction_threshold: 0.010 # m, perceived horizontal misalignment
  max_corrections: 4
  correction_pause: 0.30      # s
  pre_grasp_height: 0.08      # m above the table
hand:
  comfortable_range: 0.25     # m
  reclutch_backoff: 0.3       # returns only a little past the rest position
  clutch_toggle_time: 0.25    # s
  tremor_rms: 1.5e-4          # m per axis, 8-12 Hz (Riviere et al. 1997: 50-200 um)
  drift_rms: 1.5e-3           # m per axis, below 2 Hz
timing:
  reaction_time: 0.50         # s (assumed: simple RT about 230 ms, Woods et al. 2015, plus
                              # search for the prompted colour and an unfamiliar mapping)
  verification_time: 1.0      # s (assumed: about twice an expert's)
gaze:
  gripper_glance_probability: 0.40  # learners pursue the cursor early on (Sailer et al. 2005)
  alignment_glance_probability: 0.65  # learners check the gripper against the cube often (assumed)
  glance_duration: 0.40       # s
