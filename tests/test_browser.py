"""A real browser opens the station's self-contained Meshcat HTML and shows the scene.

Needs Debian's chromium (``.ci/run`` installs it); skipped with a reason when it is missing.
"""

import os
import shutil
import subprocess

import cv2
import numpy as np
import pytest
from image_colors import count_pixels_of_color, count_robot_blue_pixels

from mirage_drake.cli import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None and os.environ.get("CI") == "true":
    # CI installs chromium (scripts/setup): a missing browser there is a failure, not a skip.
    raise RuntimeError("CI=true but chromium is missing; scripts/setup should install it.")
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed "
                       "(apt-get install chromium); .ci/run installs it"),
]


def screenshot(html_path, png_path, width=800, height=600, wait_ms=15000):
    """Headless Chromium with software WebGL; the virtual time budget lets the meshes load."""
    subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
         "--use-angle=swiftshader", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         f"--user-data-dir={png_path.parent / 'chromium-profile'}",
         f"--window-size={width},{height}", f"--virtual-time-budget={wait_ms}",
         f"--screenshot={png_path}", html_path.as_uri()],
        check=True, timeout=180, capture_output=True)
    image = cv2.imread(str(png_path))
    assert image is not None, f"Chromium wrote no screenshot to {png_path}"
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def test_static_html_of_a_view_run_shows_robot_and_cubes(tmp_path, scenario):
    """`mirage view --html` writes a file whose screenshot has the robot and all four cubes."""
    html = tmp_path / "station.html"
    assert main(["view", "--duration", "0.1", "--html", str(html)]) == 0
    assert html.stat().st_size > 1_000_000  # Meshes are embedded: it works offline.
    rgb = screenshot(html, tmp_path / "station.png")
    for cube in scenario.cubes.cubes:
        assert count_pixels_of_color(rgb, cube.rgba) >= 20, cube.name
    assert count_robot_blue_pixels(rgb) >= 200
    # Not a flat background: the scene has structure.
    assert np.std(rgb.reshape(-1, 3), axis=0).max() > 20
