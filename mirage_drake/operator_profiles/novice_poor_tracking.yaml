# A population no checkpoint was trained on (issue 13's "other parameters"): novice_eyehand's
# operators with an eye tracker that serves them worse and eyes that go to the gripper more, so
# that the gaze rays, not the hand, mislead. Every field not named here is novice_eyehand's.
base: novice_eyehand
name: novice_poor_tracking
gaze:
  fixation_offset_deg: 2.6          # deg per axis: a mean offset of 3.3 deg, twice the 1.6 of
                                    # the default (Quest Pro centrally, Wei et al. 2023), as a
                                    # poor calibration or glasses would give (assumed)
  gripper_glance_probability: 0.55  # looks at the gripper in transport (novice: 0.40; assumed)
  alignment_glance_probability: 0.80  # and while aligning (novice_eyehand: 0.65; assumed)
