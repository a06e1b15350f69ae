"""The robot's and the gripper's protocols, their clients, and a controller emulator to test them.

The hardware station built on them is ``mirage_drake.station.hardware.MakeHardwareStation``;
``mirage hardware`` runs the teleoperation diagram on it (``mirage_drake.session.hardware``).

- ``ur_connection``: connecting to the controller in steps that each end within a timeout
  (RTDE handshake, dashboard, script port, ur-rtde's sessions), with one clear error.
- ``rtde_process``: ur-rtde's interfaces in a child process, and their proxies here (a crash
  of ur-rtde is a fault, not the end of this process).
- ``robotiq_socket``, ``robotiq_modbus``: non-blocking clients of the Robotiq 2F-85, through the
  URCap socket (port 63352) or over Modbus RTU (a serial device, or the tool's RS-485 over TCP);
  ``robotiq_link`` holds what they share (the worker thread, the state).
- ``emulator``: ``mirage emulate-ur``, a UR controller emulator that speaks RTDE, the
  dashboard server, the script port (ur-rtde's control script modelled by its registers) and
  the Robotiq socket and Modbus RTU, with faults to inject; ``rtde_protocol`` holds the RTDE
  wire format.
"""
