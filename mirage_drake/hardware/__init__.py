"""The real station and its test bed.

- ``station``: ``MakeHardwareStation`` (``MakeStation(..., hardware=True)``), the UR5e over RTDE
  (ur-rtde) and the Robotiq 2F-85 over its URCap socket, with the simulated station's ports.
- ``session``: ``mirage hardware``, the teleoperation diagram on it in real time.
- ``robotiq_socket``: a non-blocking client of the Robotiq URCap socket (port 63352).
- ``ur_emulator``: ``mirage emulate-ur``, a UR controller emulator that speaks RTDE, the
  dashboard server, the script port (ur-rtde's control script modelled by its registers) and
  the Robotiq socket, with faults to inject; ``rtde_protocol`` holds the RTDE wire format.
"""
