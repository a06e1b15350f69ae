"""What the operator sees of the robot's state: the terminal status line and the board in the
scene.
"""
