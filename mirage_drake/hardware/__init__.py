"""Hardware interfaces for the UR5e (issue 6, in progress).

So far: ``ur_emulator.UrEmulator``, a UR controller emulator that speaks RTDE and the dashboard
protocol well enough for the real ur-rtde receive client (``rtde_protocol`` holds the wire
format). The control side (servoJ through the script port), the hardware station and the
Robotiq socket are not written yet.
"""
