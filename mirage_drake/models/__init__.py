"""Models of the simulated scene: UR5e, Robotiq 2F-85, table and cubes."""
