# The default MIRAGE scenario: a UR5e with a Robotiq 2F-85 on a grey table, four 5 cm cubes
# placed at random, and the operator's perspective view from beside the table.
# Every field is optional; see docs/scenario.md for units and ranges.
seed: 0
time_step: 0.002            # s (UR e-Series control period, 500 Hz)
plant:                      # Drake's MultibodyPlantConfig; see the README's "Models"
  time_step: 0.004          # s, two control ticks (the chain and the servos run at 500 Hz)
  contact_model: hydroelastic_with_fallback   # a pressure patch where pads grip cubes
  discrete_contact_approximation: sap
  sap_near_rigid_threshold: 0.5   # the stiffness Drake's 1.0 allows at a 2 ms step
physics:
  hydroelastic: [pads, cubes]     # ... and one point for every other pair
  collision_filter: task    # no arm self-collision; shoulder and upper arm touch nothing
  pad_geometry: box         # one box per pad: its whole face grips
  cube_geometry: corners    # a 1 mm sphere in each corner meets the table and the floor
arm:
  initial_positions: [-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]   # rad
gripper:
  initial_opening: 0.085    # m
  command_period: 0.002     # s (the control step; see docs/scenario.md)
table:
  extent: [-0.55, 0.55, -0.25, 0.95]   # m, [x_min, x_max, y_min, y_max] in the base frame
  height: 0.75              # m
cubes:
  size: 0.05                # m
  mass: 0.1                 # kg
  cubes:
    - {name: red,    rgba: [0.85, 0.10, 0.10, 1.0]}
    - {name: green,  rgba: [0.10, 0.70, 0.20, 1.0]}
    - {name: blue,   rgba: [0.10, 0.25, 0.90, 1.0]}
    - {name: yellow, rgba: [0.95, 0.85, 0.10, 1.0]}
  placement:
    region: [-0.40, 0.40, 0.30, 0.65]  # m, [x_min, x_max, y_min, y_max]
    min_radius: 0.30        # m from the base axis
    max_radius: 0.70        # m
    min_separation: 0.11    # m between cube centres
camera:
  sensor:                   # Drake's CameraConfig
    width: 160
    height: 160
    focal: !FovDegrees {y: 60.0}
  eye_position: [-0.75, -0.15, 0.85]    # m: a standing operator's eyes beside the table
  target_position: [0.0, 0.45, 0.0]     # m: the middle of the workspace
visualization:              # Drake's VisualizationConfig
  publish_period: 0.03125   # s
