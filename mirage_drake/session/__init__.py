"""Live sessions: the teleoperation diagram on the real robot in real time."""
