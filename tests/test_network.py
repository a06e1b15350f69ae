"""Headset input over the network: protocol, server rules, and a streamed teleop session.

Everything runs on 127.0.0.1 with ephemeral ports; every wait has a deadline.
"""

import base64
import math
import os
import queue
import socket
import subprocess
import sys
import threading
import time
from urllib.parse import urlparse

import msgpack
import numpy as np
import pytest
from chromium import LaunchChromium, NewPage, needs_chromium
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from polling import wait_until
from pydrake.systems.analysis import Simulator

from mirage_drake.core.errors import NetworkError
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.models.robotiq_2f85 import X_FLANGE_TCP
from mirage_drake.network import protocol
from mirage_drake.network.client import HeadsetClient, stream_frames
from mirage_drake.scenario import LoadScenario
from mirage_drake.station.teleop import MakeTeleopDiagram
from mirage_drake.systems.network_operator_source import NetworkOperatorSource

TOKEN = "test-token"
HAND_START = np.array([0.0, 1.2, 0.3])


@pytest.fixture
def source():
    dut = NetworkOperatorSource(token=TOKEN, stale_after_s=0.3)
    yield dut
    dut.Close()


def frame(**kwargs):
    return OperatorInput(controller_position=HAND_START, **kwargs)


# --- Protocol -----------------------------------------------------------------------------


def test_every_message_type_round_trips():
    """encode -> decode gives back each message type's fields."""
    sample = OperatorInput(time=1.5, controller_position=np.array([0.1, 1.2, 0.3]),
                           controller_orientation=np.array([0.0, 0.0, 1.0, 0.0]), grip=True,
                           head_position=np.array([0.0, 1.7, 0.0]), tracking_valid=False)
    messages = [
        protocol.hello_message(TOKEN, "quest"),
        protocol.welcome_message(max_rate_hz=200.0, stale_after_s=0.25, control_lease_s=3.0),
        protocol.refused_message("wrong token"),
        protocol.revoked_message("control lease expired", control_lease_s=3.0),
        protocol.input_message(7, sample, t=12.25),
        protocol.state_message(3.0, [0.1, -1.2, 1.0, 0.0, 1.5, 0.0], 0.085, 1.0, "grasping"),
    ]
    for message in messages:
        decoded = protocol.decode_message(protocol.encode_message(message))
        for key, value in message.items():
            assert decoded[key] == pytest.approx(value), key
    decoded = protocol.decode_message(protocol.encode_message(messages[4]))
    back = protocol.input_to_operator_input(decoded)
    assert back.time == 12.25 and back.grip and not back.tracking_valid
    np.testing.assert_array_equal(back.controller_orientation, sample.controller_orientation)


def test_another_major_version_is_refused_with_a_reason():
    """A hello with v=2 gets a refused message that names the version."""
    assert protocol.safe_decode(msgpack.packb({"v": 2, "type": "hello"}))[1].kind == "version"


NASTY_FLOATS = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, 1e-320])
ANY_VALUE = st.recursive(
    st.none() | st.booleans() | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=20)
    | st.binary(max_size=20),
    lambda children: st.lists(children, max_size=8)
    | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=20)


@st.composite
def mutated_inputs(draw):
    base = protocol.input_message(draw(st.integers(0, 2**64 - 1)), frame(grip=True), t=1.0)
    for key in draw(st.lists(st.sampled_from(sorted(base)), max_size=4, unique=True)):
        choice = draw(st.integers(0, 4))
        if choice == 0:
            base[key] = draw(NASTY_FLOATS)
        elif choice == 1 and isinstance(base[key], list):
            base[key] = [draw(NASTY_FLOATS) for _ in base[key]]
        elif choice == 2:
            base[key] = [0.0] * draw(st.integers(0, 2000))  # Huge or short arrays.
        elif choice == 3:
            base[key] = draw(ANY_VALUE)  # Wrong types.
        else:
            del base[key]
    return base


def _check_decoder_on(data):
    message, error = protocol.safe_decode(data, max_bytes=None)
    assert (message is None) != (error is None)
    if message is not None and message["type"] == "input":
        assert protocol.input_to_operator_input(message).is_finite()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=512))
def test_fuzzed_bytes_never_raise_out_of_the_decoder(data):
    """Random bytes: the decoder returns a message or an error, never raises."""
    _check_decoder_on(data)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_inputs())
def test_fuzzed_input_messages_never_give_a_non_finite_frame(message):
    """NaN, inf, 1e308, huge arrays, wrong types in an input: no exception, no bad frame."""
    _check_decoder_on(msgpack.packb(message, use_bin_type=True))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ANY_VALUE)
def test_fuzzed_msgpack_values_never_raise_out_of_the_decoder(value):
    """Any msgpack value, or a map with it as an input field, decodes or errors cleanly."""
    _check_decoder_on(msgpack.packb(value, use_bin_type=True))
    _check_decoder_on(msgpack.packb({"v": 1, "type": "input", "seq": 1, "t": value}))


# --- Server rules -------------------------------------------------------------------------


def test_missing_or_wrong_token_is_refused(source):
    """No token or a wrong one: refused with a one-line reason, never connected."""
    with pytest.raises(NetworkError, match="wrong token"):
        HeadsetClient(source.url, "not-the-token")
    with pytest.raises(NetworkError, match="refused.*token"):
        HeadsetClient(source.url, "")
    assert not source.server.IsConnected() and source.server.RefusedCount() == 2


def test_unreachable_server_gives_a_network_error():
    """Nothing listening: a NetworkError, not a websockets traceback."""
    dut = NetworkOperatorSource(token=TOKEN)
    url = dut.url
    dut.Close()
    with pytest.raises(NetworkError, match="Cannot connect"):
        HeadsetClient(url, TOKEN, timeout_s=1.0)


def test_hello_of_another_major_version_is_refused_with_a_reason(source):
    """A v=2 hello over the wire: refused, the reason names both versions, then closed."""
    from websockets.sync.client import connect

    with connect(source.url, open_timeout=5) as websocket:
        websocket.send(msgpack.packb({"v": 2, "type": "hello", "token": TOKEN}))
        reply = protocol.decode_message(websocket.recv(timeout=5))
    assert reply["type"] == "refused"
    assert "version 2" in reply["reason"] and "speaks 1" in reply["reason"]
    assert not source.server.IsConnected()


def test_second_controlling_client_is_refused_while_the_first_is_connected(source):
    """One controller at a time; once it leaves another may connect."""
    first = HeadsetClient(source.url, TOKEN)
    with pytest.raises(NetworkError, match="another client is in control"):
        HeadsetClient(source.url, TOKEN)
    first.close()
    assert wait_until(lambda: not source.server.IsConnected())
    HeadsetClient(source.url, TOKEN).close()


# --- Control lease and keepalive ------------------------------------------------------------

LEASE_S = 1.5  # A short lease keeps the tests quick; the bounds below leave room for load.
MARGIN_S = 15.0  # A loaded machine may deliver late; waits end on the condition, not on this.


def test_a_connection_without_a_hello_is_closed_after_the_hello_timeout():
    """A client that opens the socket and sends nothing is closed once ``hello_timeout_s``
    passes (the default 2 s), and a slow one within a longer timeout is welcomed."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    dut = NetworkOperatorSource(token=TOKEN, hello_timeout_s=0.5)
    try:
        with connect(dut.url, compression=None) as silent:
            opened = time.monotonic()
            with pytest.raises(ConnectionClosed):
                silent.recv(timeout=30)
            assert time.monotonic() - opened >= 0.45
    finally:
        dut.Close()
    patient = NetworkOperatorSource(token=TOKEN, hello_timeout_s=30.0)
    try:
        with connect(patient.url, compression=None) as slow:
            time.sleep(1.0)  # Longer than the first timeout: a slow client.
            slow.send(protocol.encode_message(protocol.hello_message(TOKEN, "slow test")))
            assert protocol.decode_message(slow.recv(timeout=30))["type"] == "welcome"
    finally:
        patient.Close()


def test_silent_controller_loses_control_after_the_lease_and_another_may_connect():
    """One valid frame, then silence with the socket open: within the lease (+ margin) the
    client is told why in a revoked message and closed, the grip is released, and a second
    headset can take control."""
    dut = NetworkOperatorSource(token=TOKEN, stale_after_s=0.3, control_lease_s=LEASE_S)
    try:
        simulator = Simulator(dut)
        simulator.Initialize()
        first = HeadsetClient(dut.url, TOKEN)
        assert first.welcome["control_lease_s"] == LEASE_S
        first.send(frame(grip=True))
        assert wait_until(lambda: dut.server.Latest() is not None)
        arrival_s = dut.server.Latest().arrival_s
        assert wait_until(lambda: not first.connected, LEASE_S + MARGIN_S)
        assert time.monotonic() - arrival_s >= LEASE_S  # Not before the lease ran out.
        assert "control lease expired" in first.revoked_reason
        assert f"{LEASE_S:g} s" in first.revoked_reason
        assert dut.server.RevokedCount() == 1 and not dut.server.IsConnected()
        message, stale, _ = _sample(simulator, dut)
        assert not message.grip and stale == 1  # Released as for any disconnect.
        with pytest.raises(NetworkError, match="revoked control: control lease expired"):
            first.send(frame(grip=True))
        first.close()
        with HeadsetClient(dut.url, TOKEN) as second:  # Control is free again.
            second.send(frame(grip=True))
            assert wait_until(lambda: dut.server.Latest().connection_id
                              == dut.server.ControllerId() != 0)
            assert _sample(simulator, dut)[0].grip
    finally:
        dut.Close()


def test_only_valid_frames_renew_the_lease():
    """A client streaming valid frames keeps control past the lease; garbage (malformed,
    non-finite, repeated seq) does not renew it, so such a client is revoked."""
    dut = NetworkOperatorSource(token=TOKEN, control_lease_s=LEASE_S)
    try:
        with HeadsetClient(dut.url, TOKEN) as client:
            start = time.monotonic()
            while time.monotonic() - start < 2 * LEASE_S:  # Valid frames at 50 Hz.
                client.send(frame())
                time.sleep(0.02)
            assert client.connected and dut.server.RevokedCount() == 0
            nan = dict(protocol.input_message(10**6, frame(), t=0),
                       controller_position=[math.nan, 0, 0])
            repeated = protocol.encode_message(protocol.input_message(client.seq, frame(), t=0))

            def revoked():
                for data in (b"\xc1 garbage", msgpack.packb(nan), repeated):
                    try:
                        client.send_raw(data)
                    except NetworkError:
                        pass
                return not client.connected

            assert wait_until(revoked, LEASE_S + MARGIN_S, interval=0.02)
            assert "control lease expired" in client.revoked_reason
            assert dut.server.PacketsDropped() > 0
    finally:
        dut.Close()


def _raw_websocket(url: str) -> socket.socket:
    """A TCP socket that has done the WebSocket opening handshake, and nothing more: it never
    reads again, so it never answers a ping (a peer whose side of the link is gone)."""
    address = urlparse(url)
    link = socket.create_connection((address.hostname, address.port), timeout=10)
    key = base64.b64encode(os.urandom(16)).decode()
    link.sendall((f"GET / HTTP/1.1\r\nHost: {address.netloc}\r\nUpgrade: websocket\r\n"
                  f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                  "Sec-WebSocket-Version: 13\r\n\r\n").encode())
    response = b""
    while b"\r\n\r\n" not in response:
        chunk = link.recv(4096)
        assert chunk, "the server closed the link during the handshake"
        response += chunk
    assert response.startswith(b"HTTP/1.1 101"), response
    return link


def _client_frame(payload: bytes) -> bytes:
    """One masked binary WebSocket frame (RFC 6455 5.2), as a client must send it."""
    assert len(payload) < 65536
    header = bytes([0x82, 0x80 | 126]) + len(payload).to_bytes(2, "big")
    mask = os.urandom(4)
    return header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


def test_keepalive_closes_a_link_that_never_answers_pings():
    """A raw socket that did the handshake and streams valid frames but never reads (so never
    answers a ping): the keepalive closes it although its lease stays fresh."""
    dut = NetworkOperatorSource(token=TOKEN, control_lease_s=600.0, keepalive_interval_s=0.2,
                                keepalive_timeout_s=1.0)
    link = _raw_websocket(dut.url)
    try:
        link.sendall(_client_frame(protocol.encode_message(
            protocol.hello_message(TOKEN, "half-open"))))
        assert wait_until(dut.server.IsConnected, MARGIN_S)
        seq = 0

        def closed_by_the_server():
            nonlocal seq
            seq += 1
            try:
                link.sendall(_client_frame(protocol.encode_message(
                    protocol.input_message(seq, frame(grip=True), t=0))))
            except OSError:  # The server has closed the socket.
                pass
            return not dut.server.IsConnected()

        assert wait_until(closed_by_the_server, 30.0, interval=0.05)
        assert dut.server.Latest().seq > 1 and dut.server.RevokedCount() == 0  # Not the lease.
        link.settimeout(MARGIN_S)  # The server's side of the TCP link is closed: EOF.
        try:
            while link.recv(65536):
                pass
        except ConnectionResetError:
            pass
    finally:
        link.close()
        dut.Close()


def test_a_peer_that_stopped_reading_is_still_closed():
    """A peer that sent a frame and then never reads again, while states fill the TCP buffers
    (a send blocks, holding the connection): the lease still revokes it, the socket is shut
    down under the blocked send, and Close() returns."""
    dut = NetworkOperatorSource(token=TOKEN, control_lease_s=LEASE_S)
    link = _raw_websocket(dut.url)
    try:
        link.sendall(_client_frame(protocol.encode_message(protocol.hello_message(TOKEN))))
        link.sendall(_client_frame(protocol.encode_message(
            protocol.input_message(1, frame(), t=0))))
        assert wait_until(lambda: dut.server.Latest() is not None, MARGIN_S)
        big_state = {"type": "state", "t": 0.0, "prompt": "x" * 60000}
        for _ in range(400):  # About 24 MB: more than loopback's socket buffers hold.
            dut.server.PublishState(big_state)
            time.sleep(0.002)
        assert wait_until(lambda: dut.server.RevokedCount() == 1, LEASE_S + MARGIN_S)
        closed = threading.Event()
        threading.Thread(target=lambda: (dut.Close(), closed.set()), daemon=True).start()
        assert closed.wait(30.0), "Close() hung on a send blocked by a peer that never reads"
    finally:
        link.close()
        dut.Close()


def test_teleop_over_the_network_exits_cleanly_with_a_headset_still_connected(tmp_path):
    """`mirage teleop --source network --duration 4` with a headset streaming to the end:
    exit 0 and nothing on stderr about a RuntimeError or a traceback (the server is closed
    before the interpreter shuts down)."""
    stderr_path = tmp_path / "stderr.txt"
    with open(stderr_path, "w") as stderr:
        process = subprocess.Popen(
            [sys.executable, "-m", "mirage_drake", "teleop", "--source", "network", "--token",
             TOKEN, "--duration", "4"], stdout=subprocess.PIPE, stderr=stderr, text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: queue.Queue = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(line) for line in process.stdout],
                              daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 180.0  # Loading Drake on a busy machine is slow.
        url = None
        while True:  # Connect once the diagram runs ("Meshcat: ..." follows Initialize).
            line = lines.get(timeout=max(0.1, deadline - time.monotonic()))
            if line.startswith("Headset server: "):
                url = line.split()[2]
            if line.startswith("Meshcat: "):
                break
        stop, errors = threading.Event(), []

        def stream():
            try:
                with HeadsetClient(url, TOKEN) as client:
                    while not stop.is_set():
                        client.send(frame())
                        time.sleep(1 / 30)
            except NetworkError as e:  # The server closed at the end of --duration.
                errors.append(str(e))

        thread = threading.Thread(target=stream, daemon=True)
        thread.start()
        assert process.wait(timeout=180.0) == 0, stderr_path.read_text()
        thread.join(timeout=10.0)
        stop.set()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    err = stderr_path.read_text()
    assert "RuntimeError" not in err and "Traceback" not in err, err
    assert len(errors) == 1 and "closed the connection" in errors[0], errors  # Still in control.


def _sample(simulator, dut):
    context = simulator.get_context()
    simulator.AdvanceTo(context.get_time() + 1.0 / 90.0)
    return (dut.get_operator_input_output_port().Eval(context),
            dut.get_stale_output_port().Eval(context)[0],
            dut.get_packets_dropped_output_port().Eval(context)[0])


def test_stale_stream_releases_the_grip(source):
    """Frames stop for longer than stale_after_s: the last pose, grip and A released."""
    simulator = Simulator(source)
    simulator.Initialize()
    with HeadsetClient(source.url, TOKEN) as client:
        client.send(frame(grip=True, button_a=True))
        assert wait_until(lambda: source.server.Latest() is not None)
        message, stale, _ = _sample(simulator, source)
        assert message.grip and message.button_a and stale == 0
        time.sleep(0.5)
        message, stale, _ = _sample(simulator, source)
        assert not message.grip and not message.button_a and stale == 1
        np.testing.assert_array_equal(message.controller_position, HAND_START)
        client.send(frame(grip=True))  # The stream resumes.
        assert wait_until(lambda: source.server.Latest().seq == 2)
        assert _sample(simulator, source)[0].grip
    assert wait_until(lambda: not source.server.IsConnected())
    message, stale, _ = _sample(simulator, source)  # A disconnect is stale at once.
    assert not message.grip and stale == 1


def test_duplicate_and_out_of_order_frames_are_dropped_and_counted(source):
    """seq <= last seq never reaches the output; each is counted."""
    simulator = Simulator(source)
    simulator.Initialize()
    with HeadsetClient(source.url, TOKEN) as client:
        for seq, x in [(5, 0.1), (5, 0.2), (3, 0.3), (6, 0.4)]:
            hand = frame(grip=True)
            hand = OperatorInput(controller_position=HAND_START + [x, 0, 0], grip=True)
            client.send_raw(protocol.encode_message(protocol.input_message(seq, hand, t=0)))
        assert wait_until(lambda: source.server.Latest() is not None
                          and source.server.Latest().seq == 6)
        message, _, dropped = _sample(simulator, source)
    assert message.controller_position[0] == pytest.approx(0.4)
    assert source.server.DropCounts()["out_of_order"] == 2 and dropped == 2


def test_bad_messages_are_counted_and_never_output(source):
    """NaN, oversized, wrong version, garbage, text frames: dropped, counted, not output."""
    simulator = Simulator(source)
    simulator.Initialize()
    good = protocol.input_message(1, frame(grip=True), t=0)
    bad = [dict(good, seq=2, controller_position=[math.nan, 0, 0]),
           dict(good, seq=3, head_orientation=[math.inf, 0, 0, 0]),
           dict(good, seq=4, v=2), dict(good, seq=5, padding="x" * 5000)]
    with HeadsetClient(source.url, TOKEN) as client:
        client.send_raw(protocol.encode_message(good))
        for message in bad:
            client.send_raw(msgpack.packb(message))
        client.send_raw(b"\xc1 not msgpack")
        client.send_raw("a text frame")
        assert wait_until(lambda: source.server.PacketsDropped() == 6)
        message, _, dropped = _sample(simulator, source)
    assert dropped == 6 and message.is_finite() and source.server.Latest().seq == 1
    counts = source.server.DropCounts()
    assert counts["invalid"] == 2 and counts["version"] == 1 and counts["oversized"] == 1


def test_messages_beyond_the_rate_cap_are_dropped_and_counted():
    """A burst far above max_rate_hz: the excess is dropped and counted."""
    dut = NetworkOperatorSource(token=TOKEN, max_rate_hz=50)
    try:
        with HeadsetClient(dut.url, TOKEN) as client:
            for _ in range(100):
                client.send(frame())
            assert wait_until(lambda: dut.server.Latest() is not None
                              and dut.server.PacketsDropped() > 0)
            time.sleep(0.1)
        assert dut.server.DropCounts()["rate"] >= 50
    finally:
        dut.Close()


def test_state_messages_reach_the_client(source):
    """Connected robot inputs go back as state messages; unconnected ones are left out."""
    context = source.CreateDefaultContext()
    source.GetInputPort("position_measured").FixValue(context, np.arange(6.0))
    source.GetInputPort("supervised").FixValue(context, [1.0])
    with HeadsetClient(source.url, TOKEN) as client:
        simulator = Simulator(source, context)
        simulator.AdvanceTo(0.05)  # Publishes at t = 0 and 1/30 s.
        assert wait_until(lambda: client.latest_state is not None)
        state = client.latest_state
    assert state["joint_positions"] == list(np.arange(6.0)) and state["supervised"] == 1
    assert "gripper_opening" not in state


# --- A streamed teleop session -------------------------------------------------------------


def test_streamed_clutched_hand_motion_moves_the_tcp_like_the_scripted_source():
    """10 cm hand forward over the network, clutch held: 3 cm TCP along robot +y."""
    # A long stale time: this checks the mapping, not the stale rule (a loaded CI machine may
    # pause the streaming thread for a while).
    source = NetworkOperatorSource(token=TOKEN, stale_after_s=2.0)
    try:
        teleop = MakeTeleopDiagram(LoadScenario(data="teleop: {condition: baseline}"),
                                   source=source)
        simulator = Simulator(teleop)
        context = simulator.get_mutable_context()
        plant = teleop.GetSubsystemByName("station").GetSubsystemByName("plant")
        plant_context = plant.GetMyContextFromRoot(context)

        def tcp():
            X = plant.GetFrameByName("flange").CalcPoseInWorld(plant_context)
            return (X @ X_FLANGE_TCP).translation().copy()

        go, done = threading.Event(), threading.Event()

        def stream():
            with HeadsetClient(source.url, TOKEN) as client:
                while not go.is_set() and not done.is_set():
                    client.send(frame(grip=True))
                    time.sleep(1 / 90)
                start = time.monotonic()
                while not done.is_set():
                    s = min(1.0, (time.monotonic() - start) / 1.0)
                    client.send(OperatorInput(controller_position=HAND_START + [0, 0, 0.1 * s],
                                              grip=True))
                    time.sleep(1 / 90)

        thread = threading.Thread(target=stream, daemon=True)
        thread.start()
        assert wait_until(lambda: source.server.Latest() is not None)
        simulator.set_target_realtime_rate(1.0)
        simulator.Initialize()
        p0 = tcp()
        simulator.AdvanceTo(0.3)  # The clutch engages at the still hand.
        go.set()
        simulator.AdvanceTo(2.8)
        done.set()
        thread.join(timeout=2.0)
        np.testing.assert_allclose(tcp() - p0, [0, 0.03, 0], atol=1e-3)
        dropped = teleop.GetSubsystemByName("operator_source").get_packets_dropped_output_port()
        assert dropped.Eval(source.GetMyContextFromRoot(context))[0] == 0
    finally:
        source.Close()


def test_stream_frames_sends_increasing_seq(source):
    """The reference client paces frames and numbers them 1, 2, 3, ..."""
    frames = [(i / 90, frame(grip=True)) for i in range(9)]
    assert stream_frames(frames, source.url, TOKEN) == 9
    assert wait_until(lambda: source.server.Latest() is not None
                      and source.server.Latest().seq == 9)
    assert source.server.PacketsDropped() == 0


# --- The WebXR page -------------------------------------------------------------------------


def test_webxr_page_is_served():
    """The page server answers / with the HTML page and 404 elsewhere."""
    import urllib.error
    import urllib.request

    from mirage_drake.network.server import WebXRPageServer

    pages = WebXRPageServer()
    try:
        with urllib.request.urlopen(pages.page_url(), timeout=5) as response:
            assert b"MIRAGE headset page" in response.read()
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(pages.page_url() + "nothing", timeout=5)
    finally:
        pages.Close()


@pytest.mark.browser
@needs_chromium
def test_webxr_page_in_a_real_browser_says_hello_and_sends_a_frame(source):
    """The page's msgpack speaks the protocol: welcome, then valid frames (head gaze)."""
    playwright = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    from mirage_drake.network.server import WebXRPageServer

    pages = WebXRPageServer()
    simulator = Simulator(source)
    simulator.Initialize()
    try:
        with playwright.sync_playwright() as p:
            browser = LaunchChromium(p)
            try:
                page = NewPage(browser)
                page.goto(pages.page_url(source.url, TOKEN))
                page.click("#test")  # It connects first, then sends a 30-frame stroke.
                assert wait_until(lambda: source.server.Latest() is not None, 10.0)
                message, _, dropped = _sample(simulator, source)  # Still connected.
            finally:
                browser.close()
    finally:
        pages.Close()
    assert dropped == 0 and message.grip and source.server.Latest().seq >= 1
    # The stroke starts 0.3 m in front (WebXR -z, Unity +z) and moves 5 cm further forward.
    np.testing.assert_allclose(message.controller_position[:2], [0, 1.2])
    assert 0.3 <= message.controller_position[2] <= 0.35 + 1e-9
    np.testing.assert_allclose(message.gaze_left_direction, [0, 0, 1])
    np.testing.assert_allclose(message.gaze_right_origin, [0, 1.7, 0])


# --- The vr-client command ------------------------------------------------------------------


def _write_recording(path, count=6, times=None):
    from mirage_drake.recording.encoding import encode_operator_input
    from mirage_drake.recording.mcap import RecordingWriter
    from mirage_drake.recording.schemas import OPERATOR_INPUT_SCHEMA

    with RecordingWriter(path) as writer:
        for i, t in enumerate(times or [i / 90 for i in range(count)]):
            hand = OperatorInput(time=t, controller_position=HAND_START + [0, 0, 0.01 * i],
                                 grip=True)
            writer.write("/operator/input", t, encode_operator_input(hand),
                         OPERATOR_INPUT_SCHEMA)


def _vr_client_args(argv):
    import argparse

    from mirage_drake.network.client import add_vr_client_parser

    parser = argparse.ArgumentParser(prog="mirage")
    add_vr_client_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(["vr-client", *argv])


def test_vr_client_replays_a_recording(source, tmp_path, capsys):
    """vr-client --replay sends every /operator/input frame with increasing seq."""
    _write_recording(tmp_path / "session.mcap")
    args = _vr_client_args(["--replay", str(tmp_path / "session.mcap"), "--url", source.url,
                            "--token", TOKEN])
    assert args.run(args) == 0
    assert "Sent 6 frames" in capsys.readouterr().out
    assert wait_until(lambda: source.server.Latest() is not None
                      and source.server.Latest().seq == 6)
    np.testing.assert_allclose(source.server.Latest().frame.controller_position,
                               HAND_START + [0, 0, 0.05])


def test_vr_client_reports_the_frames_the_server_acknowledged(source, tmp_path, capsys):
    """With the source running, its states carry last_seq: vr-client reports the newest frame
    the server took (all six), and a client sees it as `acknowledged`."""
    _write_recording(tmp_path / "session.mcap", count=12)
    simulator = Simulator(source)
    simulator.set_target_realtime_rate(1.0)
    simulator.Initialize()
    done = threading.Event()

    def simulate():  # The source publishes its state (about 30 Hz) while it runs.
        while not done.is_set():
            simulator.AdvanceTo(simulator.get_context().get_time() + 0.02)

    runner = threading.Thread(target=simulate, daemon=True)
    runner.start()
    try:
        args = _vr_client_args(["--replay", str(tmp_path / "session.mcap"), "--url",
                                source.url, "--token", TOKEN])
        assert args.run(args) == 0
    finally:
        done.set()
        runner.join(timeout=10)
    out = capsys.readouterr().out
    assert "12 frames sent, the server has taken up to seq 12" in out, out
    assert "Sent 12 frames" in out


def test_state_acknowledges_the_newest_frame_and_round_trips():
    from mirage_drake.network.protocol import decode_message, encode_message, state_message

    message = decode_message(encode_message(state_message(1.0, last_seq=41)))
    assert message["last_seq"] == 41
    assert "last_seq" not in decode_message(encode_message(state_message(1.0)))


def test_vr_client_errors_are_one_line_network_errors(source, tmp_path):
    """Refused or unreachable: a NetworkError (the CLI prints it on one line)."""
    _write_recording(tmp_path / "session.mcap", count=2)
    refused = _vr_client_args(["--replay", str(tmp_path / "session.mcap"), "--url", source.url,
                               "--token", "wrong", "--as-fast-as-possible"])
    with pytest.raises(NetworkError, match="refused the connection: wrong token") as error:
        refused.run(refused)
    assert "\n" not in str(error.value)
    unreachable = _vr_client_args(["--replay", str(tmp_path / "session.mcap"), "--url",
                                   "ws://127.0.0.1:1", "--token", TOKEN])
    with pytest.raises(NetworkError, match="Cannot connect") as error:
        unreachable.run(unreachable)
    assert "\n" not in str(error.value)


def test_vr_client_says_in_one_line_why_the_server_revoked_control(tmp_path, capsys):
    """A recording with a pause longer than the lease: `mirage vr-client` stops with one
    error line that gives the server's reason (the lease), and exit status 2."""
    from mirage_drake.cli.main import main

    _write_recording(tmp_path / "pause.mcap", times=[0.0, 1 / 90, 1 / 90 + 4 * LEASE_S])
    dut = NetworkOperatorSource(token=TOKEN, control_lease_s=LEASE_S)
    try:
        assert main(["vr-client", "--replay", str(tmp_path / "pause.mcap"), "--url", dut.url,
                     "--token", TOKEN]) == 2
    finally:
        dut.Close()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mirage: error: "), err
    assert "revoked control: control lease expired: no valid input frame for 1.5 s" in err
