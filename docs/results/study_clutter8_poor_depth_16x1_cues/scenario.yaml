# This study's scenario (issue 13, item 5): the packaged clutter8 (eight cubes 6 cm apart), the
# clutter_cues checkpoint (a mix of populations, 12 x 125 decisions, with object cues), the
# paper's method (snap_radius 0: the grasp goes to the estimate).
cubes:
  cubes:
    - {name: red,    rgba: [0.85, 0.10, 0.10, 1.0]}
    - {name: green,  rgba: [0.10, 0.70, 0.20, 1.0]}
    - {name: blue,   rgba: [0.10, 0.25, 0.90, 1.0]}
    - {name: yellow, rgba: [0.95, 0.85, 0.10, 1.0]}
    - {name: purple, rgba: [0.55, 0.15, 0.75, 1.0]}
    - {name: orange, rgba: [1.00, 0.50, 0.05, 1.0]}
    - {name: cyan,   rgba: [0.10, 0.80, 0.85, 1.0]}
    - {name: pink,   rgba: [1.00, 0.45, 0.70, 1.0]}
  placement:
    min_separation: 0.06    # m, between centres (the paper's four: 0.11)
hardware:
  perception: {marker_ids: [0, 1, 2, 3, 4, 5, 6, 7]}
teleop:
  mmipn: {checkpoint: clutter_cues, snap_radius: 0.0}
