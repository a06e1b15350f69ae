"""Hardware interfaces (UR5e over RTDE, Robotiq 2F-85); see the hardware station issue."""
