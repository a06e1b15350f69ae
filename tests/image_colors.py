"""Counting pixels of a colour in an RGB image, robust to shading (hue and saturation)."""

import cv2
import numpy as np


def count_pixels_of_color(rgb: np.ndarray, rgba, hue_tolerance_deg=16.0, min_saturation=0.55,
                          max_saturation=1.0, min_value=0.2) -> int:
    """Pixels whose hue is within ``hue_tolerance_deg`` of ``rgba``'s and that are saturated."""
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb[:, :, :3], dtype=np.uint8), cv2.COLOR_RGB2HSV)
    target = cv2.cvtColor(np.uint8([[np.asarray(rgba[:3]) * 255]]), cv2.COLOR_RGB2HSV)[0, 0]
    hue = hsv[:, :, 0].astype(float) * 2  # OpenCV stores hue / 2.
    distance = np.abs((hue - float(target[0]) * 2 + 180) % 360 - 180)
    saturation = hsv[:, :, 1] / 255.0
    value = hsv[:, :, 2] / 255.0
    mask = ((distance <= hue_tolerance_deg) & (saturation >= min_saturation)
            & (saturation <= max_saturation) & (value >= min_value))
    return int(mask.sum())


# The UR5e's joint covers (Menagerie material "urblue"): light, weakly saturated blue.
UR_BLUE = (0.49, 0.678, 0.8, 1.0)


def count_robot_blue_pixels(rgb: np.ndarray) -> int:
    return count_pixels_of_color(rgb, UR_BLUE, hue_tolerance_deg=14, min_saturation=0.2,
                                 max_saturation=0.55, min_value=0.45)
