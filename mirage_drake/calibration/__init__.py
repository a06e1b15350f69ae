"""The calibrations a real cell needs: the fits (intrinsics, camera pose, headset mirror) and the
hand-eye capture.
"""
