"""HeadsetServer: the WebSocket server a headset streams its frames to (background threads).

The server never touches Drake: received frames go into a thread-safe latest-frame slot that a
Drake system samples (``NetworkOperatorSource``), and state messages come from a slot that the
system fills from a publish event; a sender thread per connection sends the newest one, so a
slow client never blocks the simulation.
"""

from __future__ import annotations

import hmac
import http.server
import importlib.resources
import logging
import threading
import time
from collections import Counter
from dataclasses import dataclass

from websockets.exceptions import ConnectionClosed
from websockets.sync.server import Server, ServerConnection, serve

from mirage_drake.errors import NetworkError
from mirage_drake.network.protocol import (
    CLIENT_TYPES,
    ProtocolError,
    encode_message,
    input_to_operator_input,
    refused_message,
    safe_decode,
    welcome_message,
)
from mirage_drake.operator_input import OperatorInput

LOGGER = logging.getLogger(__name__)
HELLO_TIMEOUT_S = 2.0  # A connection that sends no hello within this is closed.
LOG_INTERVAL_S = 1.0  # At most one log line per drop reason per interval.
RATE_BURST_S = 0.1  # The rate cap allows bursts of max_rate_hz * RATE_BURST_S messages.
FRAME_LIMIT_FACTOR = 4  # WebSocket frames beyond this x max_message_bytes close the connection.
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

    Raises:
        NetworkError: Empty token, or the address cannot be bound.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, token: str,
                 max_message_bytes: int = 4096, max_rate_hz: float = 200.0,
                 stale_after_s: float = 0.25, state_rate_hz: float = 30.0):
        if not isinstance(token, str) or not token:
            raise NetworkError("HeadsetServer needs a non-empty shared token (token=...).")
        if max_message_bytes < 256 or max_rate_hz <= 0:
            raise NetworkError(
                f"max_message_bytes must be >= 256 and max_rate_hz > 0; got "
                f"{max_message_bytes}, {max_rate_hz}.")
        self._token = token.encode()
        self._max_message_bytes = int(max_message_bytes)
        self._max_rate_hz = float(max_rate_hz)
        self._limits = {"max_rate_hz": float(max_rate_hz),
                        "max_message_bytes": int(max_message_bytes),
                        "stale_after_s": float(stale_after_s),
                        "state_rate_hz": float(state_rate_hz)}
        self._lock = threading.Lock()
        self._latest: Received | None = None
        self._dropped: Counter = Counter()
        self._controller: ServerConnection | None = None
        self._controller_id = 0
        self._next_id = 0
        self._refused = 0
        self._state_bytes: bytes | None = None
        self._state_serial = 0
        self._state_ready = threading.Condition(self._lock)
        self._closed = False
        self._log = _RateLimitedLog()
        try:
            self._server: Server = serve(
                self._Handle, host, port, compression=None,
                max_size=FRAME_LIMIT_FACTOR * self._max_message_bytes, max_queue=64,
                open_timeout=HELLO_TIMEOUT_S, ping_interval=None,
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

    def PublishState(self, message: dict) -> None:
        """Queues a state message for the controlling client (the newest replaces older)."""
        data = encode_message(message)
        with self._state_ready:
            self._state_bytes = data
            self._state_serial += 1
            self._state_ready.notify_all()

    def Close(self) -> None:
        """Closes every connection and the listening socket; idempotent."""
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
            data = connection.recv(timeout=HELLO_TIMEOUT_S)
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
            self._Receive(connection, connection_id)
        except ConnectionClosed:
            pass
        finally:
            with self._state_ready:
                self._controller = None
                self._state_ready.notify_all()
            LOGGER.info("headset %r disconnected", hello["client"])

    def _Receive(self, connection: ServerConnection, connection_id: int) -> None:
        bucket = _TokenBucket(self._max_rate_hz)
        last_seq = -1
        for data in connection:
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
            with self._lock:
                self._latest = Received(frame, last_seq, time.monotonic(), connection_id)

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


class WebXRPageServer:
    """Serves the WebXR headset page (``mirage_drake/network/webxr/index.html``) over HTTP.

    Browsers allow WebXR only in a secure context: ``http://localhost`` / ``127.0.0.1`` (e.g.
    a Quest with ``adb reverse tcp:PORT tcp:PORT``) or HTTPS. The page takes
    ``?url=ws://HOST:PORT&token=T``; ``page_url(ws_url, token)`` builds it.

    Raises:
        NetworkError: The address cannot be bound.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        page = importlib.resources.files("mirage_drake.network").joinpath(
            "webxr/index.html").read_bytes()

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 (http.server's name)
                if self.path.split("?")[0] not in ("/", "/index.html"):
                    self.send_error(404)
                    return
                self.send_response(200)
                self.send_header("Content-Type", "text/html; charset=utf-8")
                self.send_header("Content-Length", str(len(page)))
                self.end_headers()
                self.wfile.write(page)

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

    def page_url(self, ws_url: str = "", token: str = "") -> str:
        """The page's URL, with the WebSocket URL and token filled in when given."""
        from urllib.parse import urlencode

        query = urlencode({k: v for k, v in (("url", ws_url), ("token", token)) if v})
        return f"http://{self._host}:{self._port}/" + (f"?{query}" if query else "")

    def Close(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5.0)
