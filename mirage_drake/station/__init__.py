"""Station builders: the simulated station, the hardware station, its ArUco perception, and the
teleoperation diagram around either.
"""
