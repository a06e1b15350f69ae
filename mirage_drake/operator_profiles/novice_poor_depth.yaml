# A population the packaged checkpoint never saw (issue 13): novice_eyehand's operators with
# worse depth judgement and fewer corrections, so that among close cubes the gripper stops
# nearer a neighbour more often. Every field not named here is novice_eyehand's.
base: novice_eyehand
name: novice_poor_depth
perception:
  depth_bias: -0.40           # fraction: distances judged at 60%, within the 50-80% that VR
                              # depth studies report (Renner et al. 2013), worse than novice's 74%
  depth_noise: 0.045          # fraction of the viewing distance, 1.5x novice's (assumed)
reach:
  correction_threshold: 0.020 # m: content with a misalignment twice novice's (assumed)
  max_corrections: 1          # one corrective sub-movement, then the grasp (assumed)
