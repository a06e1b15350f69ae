seed: 0
time_step: 0.002
plant:
  time_step: 0.004
  use_sampled_output_ports: false
  penetration_allowance: 0.001
  stiction_tolerance: 0.0001
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: sap
  sap_near_rigid_threshold: 0.5
  contact_surface_representation: polygon
  adjacent_bodies_collision_filters: true
physics:
  collision_filter: task
  pad_geometry: box
  cube_geometry: corners
  hydroelastic: [pads, cubes]
simulator:
  integration_scheme: runge_kutta3
  max_step_size: 0.1
  accuracy: 0.0001
  use_error_control: true
  start_time: 0.0
  target_realtime_rate: 0.0
  publish_every_time_step: false
arm:
  initial_positions: [-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
  kp: [4000.0, 4000.0, 4000.0, 1000.0, 1000.0, 1000.0]
  kd: [400.0, 400.0, 400.0, 100.0, 100.0, 100.0]
gripper:
  initial_opening: 0.085
  pad_friction: 1.0
  kp: 2000.0
  kd: 50.0
  command_period: 0.002
table:
  extent: [-0.55, 0.55, -0.25, 0.95]
  height: 0.75
  friction: 0.5
cubes:
  size: 0.05
  mass: 0.1
  friction: 1.0
  hydroelastic_modulus: 10000000.0
  cubes:
  - name: red
    rgba: [0.85, 0.1, 0.1, 1.0]
  - name: green
    rgba: [0.1, 0.7, 0.2, 1.0]
  - name: blue
    rgba: [0.1, 0.25, 0.9, 1.0]
  - name: yellow
    rgba: [0.95, 0.85, 0.1, 1.0]
  - name: purple
    rgba: [0.55, 0.15, 0.75, 1.0]
  - name: orange
    rgba: [1.0, 0.5, 0.05, 1.0]
  - name: cyan
    rgba: [0.1, 0.8, 0.85, 1.0]
  - name: pink
    rgba: [1.0, 0.45, 0.7, 1.0]
  placement:
    region: [-0.4, 0.4, 0.3, 0.65]
    min_radius: 0.3
    max_radius: 0.7
    min_separation: 0.06
    random_yaw: true
  aruco_markers: false
camera:
  sensor:
    width: 160
    height: 160
    focal: !FovDegrees
      y: 60.0
    clipping_near: 0.05
    clipping_far: 5.0
    z_near: 0.06
    z_far: 4.99
    X_PB:
      translation: [0.0, 0.0, 0.0]
      rotation: {}
    X_BC:
      translation: [0.0, 0.0, 0.0]
      rotation: {}
    X_BD:
      translation: [0.0, 0.0, 0.0]
      rotation: {}
    renderer_name: mirage_vtk
    renderer_class: ''
    background:
      rgba: [0.8, 0.8980392156862745, 1.0, 1.0]
    name: operator_camera
    fps: 10.0
    capture_offset: 0.0
    output_delay: 0.0
    rgb: true
    depth: false
    label: false
    show_rgb: false
    do_compress: true
    lcm_bus: default
  eye_position: [-0.75, -0.15, 0.85]
  target_position: [0.0, 0.45, 0.0]
  own_scene_graph: true
visualization:
  lcm_bus: default
  publish_period: 0.03125
  publish_illustration: true
  default_illustration_color:
    rgba: [0.9, 0.9, 0.9, 1.0]
  publish_proximity: false
  default_proximity_color:
    rgba: [0.8, 0.0, 0.0, 1.0]
  initial_proximity_alpha: 0.5
  publish_contacts: false
  publish_inertia: false
  enable_meshcat_creation: true
  delete_on_initialization_event: true
  enable_alpha_sliders: false
operator: {}
teleop:
  condition: baseline
  headset_rate: 90.0
  mapping:
    k_m: 0.3
    headset_to_robot: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0]
    headset_to_robot_offset: [0.0, 0.0, 0.0]
    follow_orientation: false
  admittance:
    mass: 1.0
    damping: 16.0
    stiffness: 60.0
    attraction_gain: 0.1
    min_distance: 0.05
    max_offset: 0.05
  guard:
    workspace: [-0.55, 0.55, 0.15, 0.85, 0.005, 0.65]
    max_tcp_speed: 0.5
    max_tcp_angular_speed: 1.5
    max_joint_speed: 1.5
  grasp:
    speed: 0.12
    open_seconds: 0.4
    close_seconds: 1.0
    lift_height: 0.1
    grasp_height: 0.013
  mmipn:
    checkpoint: clutter_cues
    snap_radius: 0.0
  realtime_priority: 80
hardware:
  ur5e:
    robot_ip: 127.0.0.1
    servo_lookahead_time: 0.1
    servo_gain: 300.0
    watchdog_min_frequency: 10.0
    max_state_age: 0.25
    connect_timeout: 3.0
    rtde_process: child
  gripper:
    link:
      host: ''
      port: 63352
    speed: 255
    force: 100
    reply_timeout: 1.0
  camera: ''
  objects_positions: []
  perception:
    source: config
    dictionary: DICT_4X4_50
    marker_ids: [0, 1, 2, 3, 4, 5, 6, 7]
    marker_size: 0.04
    period: 0.1
    hold_s: 1.0
    estimate: table
    corner_refinement: subpix
    camera_matrix: []
    calibrated_size: []
    distortion: []
    camera_pose: []
