# Clutter: eight 5 cm cubes, centres at least 6 cm apart (1 cm between faces where
# the cubes are square to each other; turned cubes are redrawn until 5 mm apart). The open
# fingers (85 mm) straddle a neighbour here: the operator closes in along a gap or grasps the
# neighbour. `mirage sim --scenario clutter8`.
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
  # The packaged network trained among close cubes (the main README, MMIPN): the default one
  # was trained on 60 expert decisions among the paper's four cubes.
  mmipn: {checkpoint: clutter_cues}
