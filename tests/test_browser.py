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


def test_keyboard_in_a_real_browser_drives_the_robot():
    """Key presses in the Meshcat page (Chromium via Playwright) move the simulated TCP:
    ten presses of W are 10 cm of hand, 3 cm of robot along +y; Space starts a grasp."""
    playwright = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    import time

    from pydrake.geometry import Meshcat
    from pydrake.systems.analysis import Simulator

    from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.systems.meshcat_teleop_source import MeshcatTeleopSource
    from mirage_drake.teleop import HeadsetCalibration, MakeTeleopDiagram

    scenario = LoadScenario()
    meshcat = Meshcat()
    source = MeshcatTeleopSource(meshcat, calibration=HeadsetCalibration(scenario))
    diagram = MakeTeleopDiagram(scenario, meshcat, source)
    simulator = Simulator(diagram)
    simulator.Initialize()
    plant = diagram.GetSubsystemByName("station").GetSubsystemByName("plant")
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())

    def tcp():
        X = plant.GetFrameByName("flange").CalcPoseInWorld(plant_context) @ X_FLANGE_TCP
        return X.translation().copy()

    p0 = tcp()
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
            "--use-angle=swiftshader", "--disable-background-networking"])
        try:
            page = browser.new_page()
            page.goto(meshcat.web_url())
            deadline = time.time() + 30
            while meshcat.GetNumActiveConnections() < 1 and time.time() < deadline:
                time.sleep(0.1)
            # The buttons (and their key handlers) exist once the control panel shows them.
            page.get_by_text(source.button_names[0]).wait_for(timeout=60000)
            page.mouse.click(400, 300)
            for _ in range(10):
                page.keyboard.press("KeyW")
            forward = source.button_names[0]
            deadline = time.time() + 10  # The clicks reach Drake over the websocket.
            while meshcat.GetButtonClicks(forward) < 10 and time.time() < deadline:
                time.sleep(0.1)
            assert meshcat.GetButtonClicks(forward) == 10
            simulator.AdvanceTo(1.5)
            np.testing.assert_allclose(tcp() - p0, [0, 0.03, 0], atol=1.5e-3)
            page.keyboard.press("Space")
            page.wait_for_timeout(500)
            simulator.AdvanceTo(1.7)
            supervised = diagram.GetOutputPort("supervised").Eval(
                diagram.GetMyContextFromRoot(simulator.get_context()))
            assert supervised[0] == 1.0
        finally:
            browser.close()
