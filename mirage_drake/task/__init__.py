"""The tele-grasping task: its rules, its measures, the runner RunTask, the grasp demo, MMIPN
dataset generation and the operator's approach loop.
"""
