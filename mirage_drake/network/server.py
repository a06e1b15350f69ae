"""HeadsetServer: the WebSocket server a headset streams its frames to (background threads).

The server never touches Drake: received frames go into a thread-safe latest-frame slot that a
Drake system samples (``NetworkOperatorSource``), and state messages come from a slot that the
system fills from a publish event; a sender thread per connection sends the newest one, so a
slow client never blocks the simulation.

Control is a lease: the controlling client keeps it only while it sends valid ``input``
frames; after ``control_lease_s`` without one it gets a ``revoked`` message and is closed, and
another headset may connect. WebSocket keepalive pings (``keepalive_interval_s``,
``keepalive_timeout_s``) close a TCP link whose peer is gone without a FIN.
"""

from __future__ import annotations

# websockets' Server.shutdown() uses a ThreadPoolExecutor, whose module registers an exit hook
# when it is first imported; imported during interpreter shutdown (a server closed by a
# finalizer at exit) that raises "RuntimeError: can't register atexit after shutdown". Importing
# it here keeps even that late close clean (the CLI closes its server explicitly anyway).
import concurrent.futures.thread  # noqa: F401
import hmac
import http.server
import importlib.resources
import logging
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass
from urllib.parse import urlencode

from pydrake.common import FindResourceOrThrow
from websockets.exceptions import ConnectionClosed
from websockets.sync.server import Server, ServerConnection, serve

from mirage_drake.core.errors import NetworkError
from mirage_drake.core.operator_input import DEFAULT_CONTROL_LEASE_S, OperatorInput
from mirage_drake.network.protocol import (
    CLIENT_TYPES,
    ProtocolError,
    encode_message,
    input_to_operator_input,
    refused_message,
    revoked_message,
    safe_decode,
    welcome_message,
)

LOGGER = logging.getLogger(__name__)
HELLO_TIMEOUT_S = 2.0  # A connection that sends no hello within this is closed.
LOG_INTERVAL_S = 1.0  # At most one log line per drop reason per interval.
RATE_BURST_S = 0.1  # The rate cap allows bursts of max_rate_hz * RATE_BURST_S messages.
FRAME_LIMIT_FACTOR = 4  # WebSocket frames beyond this x max_message_bytes close the connection.
DEFAULT_KEEPALIVE_INTERVAL_S = 2.0  # s between WebSocket keepalive pings.
DEFAULT_KEEPALIVE_TIMEOUT_S = 5.0  # s to wait for the pong before the link is closed as dead.
LEASE_STALL_S = 0.25  # s: a lease timer that fires this late means this process stalled (frames
# may wait unread in the socket), so the server looks again for this long before revoking.
CLOSE_TIMEOUT_S = 2.0  # s for a peer to answer the closing handshake before the socket drops.
DROP_KINDS = ("malformed", "oversized", "version", "invalid", "out_of_order", "rate",
              "unexpected")


@dataclass(frozen=True)
class Received:
    """The latest valid frame: the frame (stamped with the client's t), its seq, the
    monotonic wall time it arrived (s), and which connection sent it."""

    frame: OperatorInput
    seq: int
    arrival_s: float
    connection_id: int


class _RateLimitedLog:
    """One warning line per reason at most every LOG_INTERVAL_S, with the count since."""

    def __init__(self):
        self._lock = threading.Lock()
        self._last: dict[str, float] = {}
        self._suppressed: Counter = Counter()

    def warn(self, kind: str, text: str) -> None:
        now = time.monotonic()
        with self._lock:
            last = self._last.get(kind)
            if last is not None and now - last < LOG_INTERVAL_S:
                self._suppressed[kind] += 1
                return
            suppressed, self._suppressed[kind] = self._suppressed[kind], 0
            self._last[kind] = now
        more = f" (+{suppressed} more since the last line)" if suppressed else ""
        LOGGER.warning("headset message dropped (%s): %s%s", kind, text, more)


class _TokenBucket:
    def __init__(self, rate_hz: float):
        self._rate = rate_hz
        self._capacity = max(5.0, rate_hz * RATE_BURST_S)
        self._tokens = self._capacity
        self._last = time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self._tokens = min(self._capacity, self._tokens + (now - self._last) * self._rate)
        self._last = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False


class HeadsetServer:
    """Accepts one controlling headset at a time and keeps its latest valid frame.

    Args:
        host: Interface to bind; 127.0.0.1 unless the headset is on another machine.
        port: TCP port; 0 picks a free one (see ``port``).
        token: The shared secret the client's hello must carry (compared in constant time).
        max_message_bytes: Larger messages are dropped and counted.
        max_rate_hz: Messages beyond this rate (token bucket, bursts of 0.1 s) are dropped.
        stale_after_s: Sent in the welcome (the source releases the grip after it, s).
        state_rate_hz: Sent in the welcome (the rate of state messages, Hz).
        control_lease_s: The controlling client loses control after this many seconds (wall
            time, > 0) without a valid input frame, counted from its welcome: it is sent a
            ``revoked`` message and closed, and another client may connect.
        keepalive_interval_s: Seconds between WebSocket pings to every connection (> 0).
        keepalive_timeout_s: Seconds to wait for the pong (> 0); without it the connection is
            closed as a dead link.
        hello_timeout_s: Seconds a new connection has for the WebSocket handshake and again
            for its hello (> 0); a connection that takes longer is closed.

    Raises:
        NetworkError: Empty token, a bad limit, or the address cannot be bound.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, token: str,
                 max_message_bytes: int = 4096, max_rate_hz: float = 200.0,
                 stale_after_s: float = 0.25, state_rate_hz: float = 30.0,
                 control_lease_s: float = DEFAULT_CONTROL_LEASE_S,
                 keepalive_interval_s: float = DEFAULT_KEEPALIVE_INTERVAL_S,
                 keepalive_timeout_s: float = DEFAULT_KEEPALIVE_TIMEOUT_S,
                 hello_timeout_s: float = HELLO_TIMEOUT_S):
        if not isinstance(token, str) or not token:
            raise NetworkError("HeadsetServer needs a non-empty shared token (token=...).")
        if max_message_bytes < 256 or max_rate_hz <= 0:
            raise NetworkError(
                f"max_message_bytes must be >= 256 and max_rate_hz > 0; got "
                f"{max_message_bytes}, {max_rate_hz}.")
        if not (control_lease_s > 0 and keepalive_interval_s > 0 and keepalive_timeout_s > 0
                and hello_timeout_s > 0):
            raise NetworkError(
                "control_lease_s, keepalive_interval_s, keepalive_timeout_s and hello_timeout_s "
                f"must be > 0 s; got {control_lease_s}, {keepalive_interval_s}, "
                f"{keepalive_timeout_s}, {hello_timeout_s}.")
        self._hello_timeout_s = float(hello_timeout_s)
        self._token = token.encode()
        self._max_message_bytes = int(max_message_bytes)
        self._max_rate_hz = float(max_rate_hz)
        self._control_lease_s = float(control_lease_s)
        self._limits = {"max_rate_hz": float(max_rate_hz),
                        "max_message_bytes": int(max_message_bytes),
                        "stale_after_s": float(stale_after_s),
                        "state_rate_hz": float(state_rate_hz),
                        "control_lease_s": self._control_lease_s,
                        "keepalive_interval_s": float(keepalive_interval_s),
                        "keepalive_timeout_s": float(keepalive_timeout_s)}
        self._lock = threading.Lock()
        self._latest: Received | None = None
        self._dropped: Counter = Counter()
        self._controller: ServerConnection | None = None
        self._controller_id = 0
        self._next_id = 0
        self._refused = 0
        self._revoked = 0
        self._state_bytes: bytes | None = None
        self._state_serial = 0
        self._state_ready = threading.Condition(self._lock)
        self._closed = False
        self._log = _RateLimitedLog()
        try:
            self._server: Server = serve(
                self._Handle, host, port, compression=None,
                max_size=FRAME_LIMIT_FACTOR * self._max_message_bytes, max_queue=64,
                open_timeout=self._hello_timeout_s, ping_interval=float(keepalive_interval_s),
                ping_timeout=float(keepalive_timeout_s), close_timeout=CLOSE_TIMEOUT_S,
                logger=logging.getLogger(f"{__name__}.websockets"))
        except OSError as e:
            raise NetworkError(f"Cannot serve the headset on {host}:{port}: {e}.") from e
        self._host, self._port = self._server.socket.getsockname()[:2]
        self._thread = threading.Thread(target=self._server.serve_forever,
                                        name=f"HeadsetServer :{self._port}", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        """The bound TCP port."""
        return self._port

    @property
    def url(self) -> str:
        """``ws://host:port`` of the server."""
        return f"ws://{self._host}:{self._port}"

    def Latest(self) -> Received | None:
        """The latest valid frame received (from any connection), or None."""
        with self._lock:
            return self._latest

    def IsConnected(self) -> bool:
        """Whether a controlling client is connected now."""
        with self._lock:
            return self._controller is not None

    def ControllerId(self) -> int:
        """An id of the current controlling connection (0: none); changes per connection."""
        with self._lock:
            return self._controller_id if self._controller is not None else 0

    def DropCounts(self) -> dict[str, int]:
        """Messages dropped so far, by reason (every kind in DROP_KINDS present)."""
        with self._lock:
            return {kind: self._dropped[kind] for kind in DROP_KINDS}

    def PacketsDropped(self) -> int:
        """The total of ``DropCounts``."""
        with self._lock:
            return sum(self._dropped.values())

    def RefusedCount(self) -> int:
        """Connections refused so far (bad token, version, second controller)."""
        with self._lock:
            return self._refused

    def RevokedCount(self) -> int:
        """Controllers whose lease expired so far (each was sent ``revoked`` and closed)."""
        with self._lock:
            return self._revoked

    def PublishState(self, message: dict) -> None:
        """Queues a state message for the controlling client (the newest replaces older)."""
        data = encode_message(message)
        with self._state_ready:
            self._state_bytes = data
            self._state_serial += 1
            self._state_ready.notify_all()

    def Close(self) -> None:
        """Closes every connection (close code 1001) and the listening socket, and waits for
        the connection threads to end (a peer that stopped reading holds them until its lease
        runs out and its socket is shut down); idempotent. Call it before the interpreter
        exits."""
        with self._state_ready:
            if self._closed:
                return
            self._closed = True
            self._state_ready.notify_all()
        self._server.shutdown()
        self._thread.join(timeout=5.0)

    # --- Connection handling (server threads) ---------------------------------------------

    def _Drop(self, kind: str, text: str) -> None:
        with self._lock:
            self._dropped[kind] += 1
        self._log.warn(kind, text)

    def _Refuse(self, connection: ServerConnection, reason: str) -> None:
        with self._lock:
            self._refused += 1
        LOGGER.info("headset connection from %s refused: %s", connection.remote_address, reason)
        try:
            connection.send(encode_message(refused_message(reason)))
            connection.close(code=1008, reason=reason[:100])
        except ConnectionClosed:
            pass

    def _Handle(self, connection: ServerConnection) -> None:
        try:
            data = connection.recv(timeout=self._hello_timeout_s)
        except (TimeoutError, ConnectionClosed):
            return
        hello, error = safe_decode(data, self._max_message_bytes, allowed_types=CLIENT_TYPES)
        if error is not None:
            self._Refuse(connection, f"bad hello: {error.reason}")
            return
        if hello["type"] != "hello":
            self._Refuse(connection, "the first message must be a hello")
            return
        if not hmac.compare_digest(hello["token"].encode(), self._token):
            self._Refuse(connection, "wrong token")
            return
        with self._lock:
            busy = self._controller is not None
            if not busy:
                self._next_id += 1
                self._controller, self._controller_id = connection, self._next_id
                connection_id = self._next_id
        if busy:
            self._Refuse(connection, "another client is in control; try again when it leaves")
            return
        LOGGER.info("headset %r connected from %s", hello["client"], connection.remote_address)
        sender = threading.Thread(target=self._SendStates, args=(connection,), daemon=True,
                                  name=f"HeadsetServer state sender {connection_id}")
        try:
            connection.send(encode_message(welcome_message(**self._limits)))
            sender.start()
            if not self._Receive(connection, connection_id):
                self._Revoke(connection, hello["client"])
        except ConnectionClosed:
            pass
        finally:
            self._Release(connection)
            LOGGER.info("headset %r disconnected", hello["client"])

    def _Release(self, connection: ServerConnection) -> None:
        """Gives up control if ``connection`` holds it (its state sender then stops)."""
        with self._state_ready:
            if self._controller is connection:  # A later controller keeps its control.
                self._controller = None
            self._state_ready.notify_all()

    def _Revoke(self, connection: ServerConnection, client: str) -> None:
        """The lease expired: release control first (another client may connect at once),
        then tell the client why and close."""
        with self._lock:
            self._revoked += 1
        self._Release(connection)
        reason = (f"control lease expired: no valid input frame for "
                  f"{self._control_lease_s:g} s (control_lease_s)")
        LOGGER.warning("headset %r from %s: %s; closing", client, connection.remote_address,
                       reason)
        # A peer that stopped reading can leave a send blocked on a full TCP buffer (holding the
        # connection's lock); past the close timeout the socket is shut down under it.
        watchdog = threading.Timer(2 * CLOSE_TIMEOUT_S, _Abort, args=(connection,))
        watchdog.daemon = True
        watchdog.start()
        try:
            connection.send(encode_message(revoked_message(reason, self._control_lease_s)))
            connection.close(code=1008, reason="control lease expired")
        except ConnectionClosed:
            pass
        finally:
            watchdog.cancel()

    def _Receive(self, connection: ServerConnection, connection_id: int) -> bool:
        """Takes frames until the client closes (True) or its lease expires (False)."""
        bucket = _TokenBucket(self._max_rate_hz)
        last_seq = -1
        lease_end = time.monotonic() + self._control_lease_s
        while True:
            try:
                data = connection.recv(timeout=max(0.0, lease_end - time.monotonic()))
            except TimeoutError:
                now = time.monotonic()
                if now - lease_end > LEASE_STALL_S:  # Woke late: read what arrived meanwhile.
                    lease_end = now + LEASE_STALL_S
                    continue
                return False
            except ConnectionClosed:
                return True
            if not bucket.take():
                self._Drop("rate", f"more than {self._max_rate_hz:g} messages/s")
                continue
            message, error = safe_decode(data, self._max_message_bytes,
                                         allowed_types=CLIENT_TYPES)
            if error is not None:
                self._Drop(error.kind, error.reason)
                continue
            if message["type"] != "input":
                self._Drop("unexpected", f"a {message['type']} after the hello")
                continue
            if message["seq"] <= last_seq:
                self._Drop("out_of_order", f"seq {message['seq']} <= last seq {last_seq}")
                continue
            try:
                frame = input_to_operator_input(message)
            except (ProtocolError, ValueError) as e:  # Defensive: decode checked it all.
                self._Drop("invalid", str(e))
                continue
            if not frame.is_finite():
                self._Drop("invalid", "non-finite frame")
                continue
            last_seq = message["seq"]
            now = time.monotonic()
            lease_end = now + self._control_lease_s  # Only a valid frame renews the lease.
            with self._lock:
                self._latest = Received(frame, last_seq, now, connection_id)

    def _SendStates(self, connection: ServerConnection) -> None:
        serial = 0  # The newest state so far goes out at once (serials start at 1).
        while True:
            with self._state_ready:
                while not (self._closed or self._controller is not connection
                           or self._state_serial != serial):
                    self._state_ready.wait()
                if self._closed or self._controller is not connection:
                    return
                data, serial = self._state_bytes, self._state_serial
            try:
                connection.send(data)
            except ConnectionClosed:
                return


def _Abort(connection: ServerConnection) -> None:
    """Shuts the connection's socket down, waking any thread blocked on it."""
    try:
        connection.socket.shutdown(socket.SHUT_RDWR)
    except OSError:  # Already closed.
        pass


def HeadsetPageQuery(ws_url: str = "", token: str = "", meshcat_url: str = "", eye=None,
                     target=None) -> str:
    """The headset page's query string (see ``WebXRPageServer.page_url``)."""
    def triple(v):
        return None if v is None else ",".join(f"{float(x):g}" for x in v)

    return urlencode({k: v for k, v in (
        ("url", ws_url), ("token", token), ("meshcat", meshcat_url.rstrip("/")),
        ("eye", triple(eye)), ("target", triple(target))) if v}, safe=",:/")


def HeadsetPageFiles() -> dict[str, tuple[bytes, str]]:
    """The headset page's files by URL path: (body, content type). Drake's own viewer comes from
    the installed Drake (the version that serves the scene): Drake's Meshcat serves it only
    under a content hash, which the page cannot know."""
    page = importlib.resources.files("mirage_drake.network").joinpath(
        "webxr/index.html").read_bytes()
    with open(FindResourceOrThrow("drake/geometry/meshcat.js"), "rb") as f:
        viewer = f.read()
    with open(FindResourceOrThrow("drake/geometry/meshcat.ico"), "rb") as f:
        icon = f.read()
    return {"/": (page, "text/html; charset=utf-8"),
            "/index.html": (page, "text/html; charset=utf-8"),
            "/meshcat.js": (viewer, "text/javascript; charset=utf-8"),
            "/favicon.ico": (icon, "image/x-icon")}


class WebXRPageServer:
    """Serves the WebXR headset page (``mirage_drake/network/webxr/index.html``) over HTTP.

    The page shows the running diagram's Meshcat scene (it loads Drake's ``meshcat.js``, served
    here from the installed Drake, and connects it to the Meshcat server's websocket) and, in
    one immersive-vr session, draws it and streams the controller and head over the headset
    protocol.

    Browsers allow WebXR only in a secure context: ``http://localhost`` / ``127.0.0.1`` (e.g.
    a Quest with ``adb reverse tcp:PORT tcp:PORT`` for this page, the headset server and
    Meshcat) or HTTPS. The page takes ``?url=ws://HOST:PORT&token=T&meshcat=http://HOST:PORT``
    and the operator's ``eye`` and ``target`` (m, Drake's world); ``page_url`` builds it.

    Raises:
        NetworkError: The address cannot be bound.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        files = HeadsetPageFiles()

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 (http.server's name)
                found = files.get(self.path.split("?")[0])
                if found is None:
                    self.send_error(404)
                    return
                body, content_type = found
                self.send_response(200)
                self.send_header("Content-Type", content_type)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format, *args):  # noqa: A002 (http.server's name)
                LOGGER.debug("webxr page: " + format, *args)

        try:
            self._httpd = http.server.ThreadingHTTPServer((host, port), Handler)
        except OSError as e:
            raise NetworkError(f"Cannot serve the WebXR page on {host}:{port}: {e}.") from e
        self._httpd.daemon_threads = True
        self._host, self._port = self._httpd.server_address[:2]
        self._thread = threading.Thread(target=self._httpd.serve_forever, daemon=True,
                                        name=f"WebXRPageServer :{self._port}")
        self._thread.start()

    @property
    def port(self) -> int:
        return self._port

    def page_url(self, ws_url: str = "", token: str = "", *, meshcat_url: str = "",
                 eye=None, target=None) -> str:
        """The page's URL, with what is given filled in.

        Args:
            ws_url: The headset server (``ws://HOST:PORT``).
            token: Its shared token.
            meshcat_url: Drake's Meshcat (``meshcat.web_url()``): the scene the page shows.
            eye: Where the head starts in VR (3 numbers, m, Drake's world: the scenario's
                ``camera.eye_position``).
            target: What the head faces at the start (``camera.target_position``).
        """
        query = HeadsetPageQuery(ws_url, token, meshcat_url, eye, target)
        return f"http://{self._host}:{self._port}/" + (f"?{query}" if query else "")

    def Close(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5.0)
