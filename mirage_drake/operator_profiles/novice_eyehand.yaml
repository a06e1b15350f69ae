# The novice (novice.yaml, kept as the committed studies ran it) with the eye-hand coordination of
# issue 13: the eyes lead the hand to the cube and, during the final alignment, move between the
# gripper and the cube. Every field not named here is novice.yaml's.
base: novice
name: novice_eyehand
gaze:
  alignment_glance_probability: 0.65  # learners check the gripper against the cube often (assumed)
