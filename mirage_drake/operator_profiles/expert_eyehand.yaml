# The expert (expert.yaml, kept as the committed studies ran it) with the eye-hand coordination of
# issue 13: the eyes lead the hand to the cube and, during the final alignment, move between the
# gripper and the cube. Every field not named here is expert.yaml's.
base: expert
name: expert_eyehand
gaze:
  alignment_glance_probability: 0.40  # fewer checks, the eyes mostly on the cube (assumed)
