"""The headset page (WebXR) and the state board in the Meshcat scene.

The browser tests run Debian's chromium headless through Playwright, as tests/test_browser.py
does, and wait on conditions (the scene received, the acknowledgement shown, the TCP moved),
never on a delay. A desktop browser has no XR device: what needs a headset is listed in the
README ("A headset over the network").
"""

import io
import shutil
import threading
import time
import urllib.request
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import numpy as np
import pytest
from chromium import CHROMIUM, CHROMIUM_ARGS, LaunchChromium, NewPage, needs_chromium

TIMEOUT_MS = 120_000  # A loaded 2-core machine renders the scene in software: be patient.
# The headset server's wall-clock limits, set far past any stall of a loaded machine (Chromium's
# timers have stalled 5.4 s on CI): these tests are about the page; test_network tests limits.
PATIENT_LIMITS = dict(stale_after_s=60.0, control_lease_s=120.0, hello_timeout_s=60.0)


def test_page_server_serves_the_page_and_drakes_viewer():
    """The page, Drake's own meshcat.js (byte for byte the installed one) beside it, and a URL
    that carries the headset server, the token, the Meshcat URL and the operator's eyes."""
    from pydrake.common import FindResourceOrThrow

    from mirage_drake.network.server import WebXRPageServer

    server = WebXRPageServer()
    try:
        url = server.page_url("ws://127.0.0.1:9", "s3cret", meshcat_url="http://localhost:7000/",
                              eye=[-0.75, -0.15, 0.85], target=[0, 0.45, 0])
        query = parse_qs(urlparse(url).query)
        assert query == {"url": ["ws://127.0.0.1:9"], "token": ["s3cret"],
                         "meshcat": ["http://localhost:7000"], "eye": ["-0.75,-0.15,0.85"],
                         "target": ["0,0.45,0"]}
        page = urllib.request.urlopen(url).read().decode()
        assert "Enter VR" in page and "Send a test frame" in page
        viewer = urllib.request.urlopen(f"http://127.0.0.1:{server.port}/meshcat.js").read()
        with open(FindResourceOrThrow("drake/geometry/meshcat.js"), "rb") as f:
            assert viewer == f.read()
    finally:
        server.Close()


def test_board_image_draws_each_line():
    """The board's image has text (bright pixels) on every line given, the prompt on a
    lighter band than the rest."""
    from mirage_drake.display.meshcat_status import _LINE_PIXELS, RenderBoardImage

    image = RenderBoardImage(["Prompt", "clutch on | direct", "TCP (0, 0, 0) m"])
    for line in range(3):
        band = image[line * _LINE_PIXELS:(line + 1) * _LINE_PIXELS]
        assert (band > 200).sum() > 50, line
    assert np.median(image[:_LINE_PIXELS]) > np.median(image[_LINE_PIXELS:]) + 30
    assert (image[3 * _LINE_PIXELS:] > 200).sum() == 0  # Nothing past the third line.


def test_status_line_redraws_the_board_at_its_own_rate():
    """With a board the state goes to it too: the prompt first, then clutch, mode, TCP, target,
    IK, input age, RTF and the keys; redrawn once per board period however often Update runs."""
    from pydrake.systems.analysis import Simulator

    from mirage_drake.core.operator_input import OperatorInput
    from mirage_drake.display.status_line import TeleopStatusLine
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.station.teleop import MakeTeleopDiagram
    from mirage_drake.systems.scripted_operator_source import ScriptedOperatorSource

    class Board:
        def __init__(self):
            self.shown = []

        def Show(self, lines):
            self.shown.append(list(lines))

    diagram = MakeTeleopDiagram(LoadScenario(), source=ScriptedOperatorSource(
        lambda t: OperatorInput(controller_position=[0, 1.2, 0.3], grip=False)))
    simulator = Simulator(diagram)
    board = Board()
    line = TeleopStatusLine(diagram, stream=io.StringIO(), board=board, prompt="Do this",
                            keys=lambda: "keys received 0", board_period_s=3600.0)
    for _ in range(5):
        simulator.AdvanceTo(simulator.get_context().get_time() + 0.01)
        line.Update(simulator.get_context())
    assert len(board.shown) == 1
    prompt, mode, tcp, rest, keys = board.shown[0]
    assert prompt == "Do this" and "clutch off" in mode and "direct" in mode
    assert tcp.startswith("TCP (") and "target -" in tcp
    assert "IK ok" in rest and "input age" in rest and "RTF" in rest
    assert keys == "keys received 0"


def _TcpAfterForward(page, tcp, before, metres):
    """The TCP once it has moved ``metres`` forward (+y) of ``before`` (or at the timeout):
    ``tcp`` is the list the simulation thread appends the TCP to."""
    deadline = time.monotonic() + TIMEOUT_MS / 1000
    while tcp[-1][1] - before[1] < metres and time.monotonic() < deadline:
        page.wait_for_timeout(50)
    return tcp[-1].copy()


def _RunWhileBrowsing(simulator, browse, after_step=None):
    """Advances ``simulator`` in real time on this thread (Drake's Meshcat is used from the
    thread that made it) while ``browse()`` runs on another; returns what it returns."""
    result, error, done = {}, [], threading.Event()

    def run():
        try:
            result["value"] = browse()
        except BaseException as e:  # Re-raised on the test's thread.
            error.append(e)
        finally:
            done.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    simulator.set_target_realtime_rate(1.0)
    context = simulator.get_context()
    while not done.is_set():
        simulator.AdvanceTo(context.get_time() + 0.02)
        if after_step is not None:
            after_step(context)
    thread.join()
    if error:
        raise error[0]
    return result.get("value")


@pytest.mark.browser
@needs_chromium
def test_headset_page_loads_the_scene_connects_and_its_test_frame_moves_the_robot():
    """The headset page in Chromium: it loads the running diagram's Meshcat scene (the robot
    and the state board), Enter VR is disabled with the reason (no XR device), and Send a test
    frame connects, is acknowledged by the state's last_seq, shows the robot's reply, and moves
    the robot's TCP forward in the diagram: the 5 cm stroke is 1.5 cm (k_m = 0.3) along +y (the
    default calibration).

    The source's stale limit is 60 s here, not 0.25 s, its control lease 120 s, not 3 s, and
    its hello timeout 60 s, not 2 s (PATIENT_LIMITS): on a loaded 2-core machine Chromium's
    timers stall for seconds (5.4 s seen on CI), and a stall past the stale limit lets the
    clutch go (the page then says so) and loses part of the stroke, one past the lease ends
    control (the page says the stroke was cut), and a handshake and hello slower than the hello
    timeout are closed before the page is welcomed (the page says it cannot connect). The
    limits are tested in test_network."""
    playwright = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    from pydrake.common.value import AbstractValue
    from pydrake.geometry import Meshcat
    from pydrake.systems.analysis import Simulator

    from mirage_drake.display.meshcat_status import MakeOperatorStatus
    from mirage_drake.network.server import WebXRPageServer
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.station.teleop import MakeTeleopDiagram
    from mirage_drake.systems.network_operator_source import NetworkOperatorSource

    scenario = LoadScenario()
    meshcat = Meshcat()
    source = NetworkOperatorSource(token="s3cret", **PATIENT_LIMITS)
    page_server = WebXRPageServer()
    try:
        diagram = MakeTeleopDiagram(scenario, meshcat, source)
        simulator = Simulator(diagram)
        diagram.GetInputPort("prompt").FixValue(simulator.get_mutable_context(),
                                                AbstractValue.Make("Grasp the red cube"))
        simulator.Initialize()
        status = MakeOperatorStatus(diagram, meshcat, scenario, source, stream=io.StringIO())
        tcp = []  # The TCP after each step, appended on the simulating thread.

        def after_step(context):
            tcp.append(diagram.GetOutputPort("X_RT_measured").Eval(
                diagram.GetMyContextFromRoot(context)).translation().copy())
            status.Update(context)

        url = page_server.page_url(source.url, "s3cret", meshcat_url=meshcat.web_url(),
                                   eye=scenario.camera.eye_position,
                                   target=scenario.camera.target_position)

        def browse():
            seen = {}
            with playwright.sync_playwright() as p:
                browser = LaunchChromium(p)
                try:
                    page = NewPage(browser, viewport={"width": 480, "height": 360})
                    page.goto(url)
                    # The scene: the robot's geometry and the board, from Drake's Meshcat.
                    page.wait_for_function("""() => {
                        const v = window.mirageHeadset.viewer();
                        if (!v) return false;
                        const c = v.scene_tree.children;
                        return c.drake && c.drake.children.illustration &&
                            Object.keys(c.drake.children.illustration.children).length > 3 &&
                            c.mirage !== undefined; }""", timeout=TIMEOUT_MS)
                    page.wait_for_function(
                        "() => !document.getElementById('xr-reason').textContent"
                        ".startsWith('Checking')", timeout=TIMEOUT_MS)
                    # What Enter VR calls exists in this Drake's viewer, and the camera goes
                    # to the operator's eyes (the XR session itself needs a headset).
                    seen["xr_api"] = page.evaluate("""() => {
                        const v = window.mirageHeadset.viewer();
                        window.mirageHeadset.placeCameraAtEyes();
                        const p = v.camera.position;
                        return [typeof v.enable_webxr, typeof v.renderer.xr.setSession,
                                typeof v.renderer.xr.setReferenceSpaceType,
                                [p.x, p.y, p.z]]; }""")
                    seen["enter_disabled"] = page.is_disabled("#enter")
                    seen["xr_reason"] = page.text_content("#xr-reason")
                    seen["tcp_before"] = tcp[-1].copy()
                    page.click("#test")
                    try:
                        page.wait_for_function(
                            "() => document.getElementById('reply').textContent"
                            ".includes('moved')", timeout=TIMEOUT_MS)
                    finally:
                        for key in ("sent", "acked", "reply", "prompt", "status"):
                            seen[key] = page.text_content("#" + key)
                        print("The page's lines:", seen)
                    # The robot follows the frames: wait for the TCP (14 mm of the 15 mm).
                    seen["tcp_after"] = _TcpAfterForward(page, tcp, seen["tcp_before"], 14e-3)
                finally:
                    browser.close()
            return seen

        seen = _RunWhileBrowsing(simulator, browse, after_step)
    finally:
        source.Close()
        page_server.Close()
    assert seen["xr_api"][:3] == ["function"] * 3
    eye = scenario.camera.eye_position
    np.testing.assert_allclose(seen["xr_api"][3], [eye[0], eye[2], -eye[1]])  # z up -> y up.
    assert seen["enter_disabled"], seen["xr_reason"]
    assert seen["xr_reason"].startswith("Enter VR is off: this browser has"), seen["xr_reason"]
    assert seen["sent"].startswith("Sent: test frames seq 1-30"), seen["sent"]
    assert "last_seq is 30" in seen["acked"], seen["acked"]
    assert seen["reply"].startswith("Robot's reply: joints"), seen["reply"]
    assert seen["prompt"] == "Prompt: Grasp the red cube"
    moved = seen["tcp_after"] - seen["tcp_before"]
    np.testing.assert_allclose(moved, [0, 0.015, 0], atol=1e-3)  # Forward is robot +y.


@pytest.mark.browser
@needs_chromium
def test_meshcat_page_board_counts_the_keys_that_arrive():
    """On the Meshcat page itself (no panel opened) the board is in the scene with its text
    texture, and the key counter counts the presses that reached Drake, naming the last key."""
    playwright = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    from pydrake.geometry import Meshcat

    from mirage_drake.display.meshcat_status import KeyPressCounter, MeshcatStatusBoard
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.systems.meshcat_teleop_source import MeshcatTeleopSource

    meshcat = Meshcat()
    source = MeshcatTeleopSource(meshcat)
    counter = KeyPressCounter(meshcat, source.button_names)
    board = MeshcatStatusBoard(meshcat, LoadScenario())
    assert counter.Text().startswith("keys received 0")
    board.Show(["prompt", counter.Text()])
    with playwright.sync_playwright() as p:
        browser = LaunchChromium(p)
        try:
            page = NewPage(browser, viewport={"width": 480, "height": 360})
            page.goto(meshcat.web_url())
            page.wait_for_function("""() => {
                const n = viewer.scene_tree.find(["mirage", "status_board", "sign", "<object>"]);
                let textured = false;
                n.object.traverse((o) => { if (o.material && o.material.map &&
                                               o.material.map.image) textured = true; });
                return textured; }""", timeout=TIMEOUT_MS)
            page.get_by_text(source.button_names[0]).wait_for(timeout=TIMEOUT_MS)
            page.mouse.click(240, 180)
            for key in ("KeyW", "KeyW", "KeyD"):
                page.keyboard.press(key)
            deadline = time.monotonic() + TIMEOUT_MS / 1000
            while (sum(meshcat.GetButtonClicks(n) for n in source.button_names) < 3
                   and time.monotonic() < deadline):
                time.sleep(0.05)
        finally:
            browser.close()
    assert counter.Text() == "keys received 3 (last: D)"


@pytest.mark.browser
@needs_chromium
def test_the_page_tries_again_until_a_late_server_welcomes_it_and_a_refusal_is_final():
    """Connect before the server is up: the page says it cannot connect and tries again, and is
    welcomed once the server listens (a headset opened before `mirage teleop`, or a server too
    slow to answer on a loaded machine). A wrong token is refused once, not retried."""
    playwright = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    import socket

    from mirage_drake.network.server import HeadsetServer, WebXRPageServer

    with socket.socket() as probe:  # A port nobody listens on (yet).
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    status = "() => document.getElementById('status').textContent"
    page_server, server, seen = WebXRPageServer(), None, {}
    try:
        with playwright.sync_playwright() as p:
            browser = LaunchChromium(p)
            try:
                page = NewPage(browser, viewport={"width": 480, "height": 360})
                page.goto(page_server.page_url(f"ws://127.0.0.1:{port}", "s3cret"))
                page.click("#connect")
                page.wait_for_function(f"() => ({status})().includes('trying again')",
                                       timeout=TIMEOUT_MS)
                seen["retrying"] = page.evaluate(status)
                server = HeadsetServer("127.0.0.1", port, token="s3cret", hello_timeout_s=60.0)
                page.wait_for_function("() => window.mirageHeadset.connected()",
                                       timeout=TIMEOUT_MS)
                seen["connected"] = page.evaluate(status)
                page.close()
                page = NewPage(browser, viewport={"width": 480, "height": 360})
                page.goto(page_server.page_url(f"ws://127.0.0.1:{port}", "wrong"))
                page.click("#connect")
                page.wait_for_function(f"() => ({status})().startsWith('Refused')",
                                       timeout=TIMEOUT_MS)
                # A retry would be scheduled when the refused socket closes.
                page.wait_for_function("() => window.mirageHeadset.socketState() === 3",
                                       timeout=TIMEOUT_MS)  # WebSocket.CLOSED
                seen["refused"] = page.evaluate(status)
                seen["retry_pending"] = page.evaluate("() => window.mirageHeadset.retrying()")
                seen["refused_count"] = server.RefusedCount()
            finally:
                browser.close()
    finally:
        page_server.Close()
        if server is not None:
            server.Close()
    assert seen["retrying"].startswith(f"Cannot connect to ws://127.0.0.1:{port}"), seen
    assert "; trying again in " in seen["retrying"], seen["retrying"]
    assert seen["connected"].startswith("Connected"), seen["connected"]
    assert seen["refused"] == "Refused: wrong token", seen["refused"]
    assert seen["retry_pending"] is False and seen["refused_count"] == 1, seen


@pytest.mark.browser
@needs_chromium
def test_enter_vr_follows_what_the_browser_supports():
    """Enter VR is disabled with the reason when navigator.xr is missing, enabled when the
    browser reports immersive-vr support (a stand-in navigator.xr), and a refused session
    request is shown, not thrown."""
    playwright = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    from mirage_drake.network.server import WebXRPageServer

    server = WebXRPageServer()
    no_xr = "Object.defineProperty(navigator, 'xr', { value: undefined });"
    fake_xr = """Object.defineProperty(navigator, 'xr', { value: {
        isSessionSupported: async (mode) => mode === 'immersive-vr',
        requestSession: async () => { throw new Error('no device in this test'); } } });"""
    reasons = {}
    try:
        with playwright.sync_playwright() as p:
            browser = LaunchChromium(p)
            try:
                for name, script in (("none", no_xr), ("supported", fake_xr)):
                    page = NewPage(browser, viewport={"width": 480, "height": 360})
                    page.add_init_script(script)
                    page.goto(server.page_url("ws://127.0.0.1:9", "t"))
                    page.wait_for_function(
                        "() => !document.getElementById('xr-reason').textContent"
                        ".startsWith('Checking')", timeout=TIMEOUT_MS)
                    reasons[name] = (page.is_disabled("#enter"),
                                     page.text_content("#xr-reason"),
                                     page.text_content("#scene-status"))
                    if name == "supported":
                        page.click("#enter")
                        page.wait_for_function(
                            "() => document.getElementById('xr-reason').textContent"
                            ".startsWith('Enter VR failed')", timeout=TIMEOUT_MS)
                        reasons["refused"] = page.text_content("#xr-reason")
                    page.close()
            finally:
                browser.close()
    finally:
        server.Close()
    disabled, reason, scene = reasons["none"]
    assert disabled and "navigator.xr is missing" in reason, reason
    assert scene.startswith("No scene: the page was opened without ?meshcat="), scene
    disabled, reason, _ = reasons["supported"]
    assert not disabled and reason.startswith("Enter VR: no scene was loaded"), reason
    assert reasons["refused"] == "Enter VR failed: no device in this test"


@pytest.mark.browser
@needs_chromium
def test_the_https_gateway_serves_the_page_and_relays_the_scene_and_the_stream(tmp_path):
    """Over HTTPS (a self-signed certificate made with openssl, as the README says) the page
    loads Drake's viewer, gets the scene through wss://.../meshcat and the headset protocol
    through wss://.../headset: its test frames are acknowledged by the headset server."""
    import subprocess

    playwright = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    from pydrake.geometry import Box, Meshcat, Rgba
    from pydrake.systems.analysis import Simulator

    from mirage_drake.network.gateway import HttpsHeadsetGateway
    from mirage_drake.systems.network_operator_source import NetworkOperatorSource

    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
                    "-keyout", str(key), "-out", str(cert), "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1"], check=True, capture_output=True)
    meshcat = Meshcat()
    meshcat.SetObject("/gateway_test/box", Box(0.1, 0.1, 0.1), Rgba(1, 0, 0, 1))
    source = NetworkOperatorSource(token="s3cret", **PATIENT_LIMITS)
    gateway = HttpsHeadsetGateway(source.url, meshcat.web_url(), certfile=str(cert),
                                  keyfile=str(key), host="127.0.0.1")
    try:
        url = gateway.page_url("127.0.0.1", "s3cret")
        assert url.startswith("https://127.0.0.1:") and "url=wss://127.0.0.1:" in url

        def browse():
            with playwright.sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=[
                    *CHROMIUM_ARGS, "--ignore-certificate-errors"])
                try:
                    page = NewPage(browser, viewport={"width": 320, "height": 240})
                    page.goto(url)
                    page.wait_for_function("""() => {
                        const v = window.mirageHeadset.viewer();
                        return v && v.scene_tree.children.gateway_test !== undefined; }""",
                                           timeout=TIMEOUT_MS)
                    secure = page.evaluate("() => window.isSecureContext")
                    page.click("#test")
                    page.wait_for_function(
                        "() => document.getElementById('acked').textContent.length > 0",
                        timeout=TIMEOUT_MS)
                    return secure, page.text_content("#acked")
                finally:
                    browser.close()

        simulator = Simulator(source)
        simulator.Initialize()
        secure, acked = _RunWhileBrowsing(simulator, browse)
    finally:
        gateway.Close()
        source.Close()
    assert secure
    assert "last_seq is 30" in acked, acked


IWER = Path(__file__).resolve().parent / "vendor" / "iwer" / "iwer-2.5.0.min.js"


@pytest.mark.browser
@needs_chromium
def test_in_an_emulated_quest_one_session_draws_the_scene_and_streams_the_controller():
    """With Meta's WebXR emulator (IWER, an emulated Quest 3 in place of the browser's
    navigator.xr), Enter VR starts one immersive session in which Drake's viewer presents the
    scene (its XR handling ran) and the page streams the right controller: frames arrive with
    the squeeze as the clutch and valid tracking, and 10 cm of controller forward (WebXR -z)
    moves the TCP 3 cm along +y. (The emulator's offset reference spaces do not follow the
    spec, so where Drake's viewer puts the head is left to a real headset.)"""
    playwright = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    from pydrake.geometry import Meshcat
    from pydrake.systems.analysis import Simulator

    from mirage_drake.network.server import WebXRPageServer
    from mirage_drake.scenario import LoadScenario
    from mirage_drake.station.teleop import MakeTeleopDiagram
    from mirage_drake.systems.network_operator_source import NetworkOperatorSource

    scenario = LoadScenario()
    meshcat = Meshcat()
    source = NetworkOperatorSource(token="s3cret", **PATIENT_LIMITS)  # See above.
    page_server = WebXRPageServer()
    try:
        diagram = MakeTeleopDiagram(scenario, meshcat, source)
        simulator = Simulator(diagram)
        simulator.Initialize()
        tcp = []

        def after_step(context):
            tcp.append(diagram.GetOutputPort("X_RT_measured").Eval(
                diagram.GetMyContextFromRoot(context)).translation().copy())

        url = page_server.page_url(source.url, "s3cret", meshcat_url=meshcat.web_url(),
                                   eye=scenario.camera.eye_position,
                                   target=scenario.camera.target_position)

        def browse():
            seen = {}
            with playwright.sync_playwright() as p:
                browser = LaunchChromium(p)
                try:
                    page = NewPage(browser, viewport={"width": 320, "height": 240})
                    page.add_init_script(path=str(IWER))
                    page.add_init_script(
                        "window.iwerDevice = new IWER.XRDevice(IWER.metaQuest3);"
                        "window.iwerDevice.installRuntime({ forceInstall: true });")
                    page.goto(url)
                    page.wait_for_function(
                        "() => window.mirageHeadset.viewer() && "
                        "window.mirageHeadset.viewer().scene_tree.children.drake",
                        timeout=TIMEOUT_MS)
                    page.wait_for_selector("#enter:not([disabled])", timeout=TIMEOUT_MS)
                    seen["xr_reason"] = page.text_content("#xr-reason")
                    page.evaluate("""() => { const c = window.iwerDevice.controllers.right;
                        c.position.set(0.2, 1.2, -0.3); c.updateButtonValue('squeeze', 1); }""")
                    page.click("#enter")
                    page.wait_for_function("""() => {
                        const v = window.mirageHeadset.viewer();
                        return v.renderer.xr.isPresenting && v.webxr_session_active; }""",
                                           timeout=TIMEOUT_MS)
                    deadline = time.monotonic() + TIMEOUT_MS / 1000
                    while source.server.Latest() is None and time.monotonic() < deadline:
                        page.wait_for_timeout(50)
                    seen["first"] = source.server.Latest()
                    seen["tcp_before"] = tcp[-1].copy()
                    page.evaluate("""() => new Promise((resolve) => {
                        const c = window.iwerDevice.controllers.right; let k = 0;
                        const timer = setInterval(() => {
                            c.position.z -= 0.002;
                            if (++k === 50) { clearInterval(timer); resolve(); } }, 16); })""")
                    seen["tcp_after"] = _TcpAfterForward(page, tcp, seen["tcp_before"], 0.029)
                finally:
                    browser.close()
            return seen

        seen = _RunWhileBrowsing(simulator, browse, after_step)
    finally:
        source.Close()
        page_server.Close()
    assert seen["xr_reason"] == "Enter VR: the scene and the stream, one session."
    first = seen["first"]
    assert first is not None and first.frame.grip and first.frame.tracking_valid
    np.testing.assert_allclose(seen["tcp_after"] - seen["tcp_before"], [0, 0.03, 0], atol=1.5e-3)
