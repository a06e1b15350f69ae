# The default scenario as a study stored it before the scenario held Drake's own configs
# (tests/test_scenario.py: the old fields are refused by name, and rewritten to today's).
seed: 0
time_step: 0.002
physics:
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: sap
  sap_near_rigid_threshold: 0.5
  sampled_output_ports: false
  collision_filter: task
  pad_geometry: box
  cube_geometry: corners
  hydroelastic: [pads, cubes]
  plant_time_step: 0.004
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
  placement:
    region: [-0.4, 0.4, 0.3, 0.65]
    min_radius: 0.3
    max_radius: 0.7
    min_separation: 0.11
    random_yaw: true
  aruco_markers: false
camera:
  width: 160
  height: 160
  fov_y_deg: 60.0
  eye_position: [-0.75, -0.15, 0.85]
  target_position: [0.0, 0.45, 0.0]
  near: 0.05
  far: 5.0
  own_scene_graph: true
visualization:
  publish_period: 0.03125
  show_collision_geometry: false
  show_contact_forces: false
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
    interface: socket
    host: ''
    port: 63352
    modbus_device: ''
    rs485_port: 54321
    slave_id: 9
    baudrate: 115200
    speed: 255
    force: 100
    reply_timeout: 1.0
  camera: ''
  objects_positions: []
  perception:
    source: config
    dictionary: DICT_4X4_50
    marker_ids: [0, 1, 2, 3]
    marker_size: 0.04
    period: 0.1
    hold_s: 1.0
    estimate: table
    corner_refinement: subpix
    camera_matrix: []
    calibrated_size: []
    distortion: []
    camera_pose: []
