"""A real browser opens the station's self-contained Meshcat HTML and shows the scene.

Each waits on what it checks (the scene drawn, the clicks received), not on a delay.

Needs Debian's chromium (``.ci/run`` installs it); skipped with a reason when it is missing.
"""


import cv2
import numpy as np
import pytest
from chromium import LaunchChromium, NewPage, needs_chromium
from image_colors import count_pixels_of_color, count_robot_blue_pixels

from mirage_drake.cli.main import main

pytestmark = [pytest.mark.browser, needs_chromium]


def _scene_is_drawn(rgb, scenario) -> bool:
    """The robot and all four cubes are on the screen."""
    return (all(count_pixels_of_color(rgb, cube.rgba) >= 20 for cube in scenario.cubes.cubes)
            and count_robot_blue_pixels(rgb) >= 200)


def screenshot_when(html_path, png_path, drawn, width=800, height=600, timeout_s=240):
    """Opens the page in headless Chromium (Playwright, software WebGL) and takes screenshots
    until ``drawn(rgb)`` holds (the embedded meshes decode at the machine's pace: on a loaded
    one that takes long) or ``timeout_s`` passes; returns the last one."""
    import time

    playwright = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    with playwright.sync_playwright() as p:
        browser = LaunchChromium(p)
        try:
            page = NewPage(browser, viewport={"width": width, "height": height})
            page.goto(html_path.as_uri(), timeout=timeout_s * 1000)
            deadline = time.monotonic() + timeout_s
            while True:
                page.screenshot(path=str(png_path))
                image = cv2.imread(str(png_path))
                assert image is not None, f"Chromium wrote no screenshot to {png_path}"
                rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
                if drawn(rgb) or time.monotonic() > deadline:
                    return rgb
                page.wait_for_timeout(500)
        finally:
            browser.close()


def test_static_html_of_a_view_run_shows_robot_and_cubes(tmp_path, scenario):
    """`mirage view --html` writes a file whose screenshot has the robot and all four cubes."""
    html = tmp_path / "station.html"
    assert main(["view", "--duration", "0.1", "--html", str(html)]) == 0
    assert html.stat().st_size > 1_000_000  # Meshes are embedded: it works offline.
    rgb = screenshot_when(html, tmp_path / "station.png",
                          lambda rgb: _scene_is_drawn(rgb, scenario))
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
    from mirage_drake.station.headset import HeadsetCalibration
    from mirage_drake.station.teleop import MakeTeleopDiagram
    from mirage_drake.systems.meshcat_teleop_source import MeshcatTeleopSource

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
        browser = LaunchChromium(p)
        try:
            page = NewPage(browser)
            page.goto(meshcat.web_url())
            deadline = time.time() + 120
            while meshcat.GetNumActiveConnections() < 1 and time.time() < deadline:
                time.sleep(0.1)
            # The buttons (and their key handlers) exist once the control panel shows them.
            page.get_by_text(source.button_names[0]).wait_for()  # The page's PAGE_TIMEOUT_MS.
            page.mouse.click(400, 300)
            for _ in range(10):
                page.keyboard.press("KeyW")
            forward, grasp = source.button_names[0], source.button_names[-1]

            def wait_for_clicks(button, count):  # They reach Drake over the websocket.
                deadline = time.time() + 120
                while meshcat.GetButtonClicks(button) < count and time.time() < deadline:
                    time.sleep(0.05)
                assert meshcat.GetButtonClicks(button) == count, button

            wait_for_clicks(forward, 10)
            simulator.AdvanceTo(1.5)
            np.testing.assert_allclose(tcp() - p0, [0, 0.03, 0], atol=1.5e-3)
            page.keyboard.press("Space")
            wait_for_clicks(grasp, 1)
            simulator.AdvanceTo(1.7)
            supervised = diagram.GetOutputPort("supervised").Eval(
                diagram.GetMyContextFromRoot(simulator.get_context()))
            assert supervised[0] == 1.0
        finally:
            browser.close()
