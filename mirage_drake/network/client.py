"""The reference headset client: streams OperatorInput frames (e.g. a recording's) to a server.

``mirage vr-client --replay FILE.mcap --url ws://127.0.0.1:PORT --token T`` plays a session
log's ``/operator/input`` frames to a running ``NetworkOperatorSource`` at their recorded rate.
A server that revokes control (its lease expired: no valid frame for ``control_lease_s``) makes
it stop with one line that gives the server's reason.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.sync.client import ClientConnection, connect

from mirage_drake.core.errors import NetworkError
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.network.protocol import (
    SERVER_TYPES,
    encode_message,
    hello_message,
    input_message,
    safe_decode,
)
from mirage_drake.recording.encoding import decode_operator_input
from mirage_drake.recording.mcap import read_recording

CONNECT_TIMEOUT_S = 5.0
MAX_SERVER_MESSAGE_BYTES = 64 * 1024
KEEPALIVE_INTERVAL_S = 2.0  # s between pings to the server (a dead server link is closed).
KEEPALIVE_TIMEOUT_S = 5.0  # s to wait for the server's pong.
REASON_WAIT_S = 1.0  # s to wait for a revoked message still in flight when a send fails.


class HeadsetClient:
    """A controlling client: connects, says hello, sends frames with increasing seq.

    A background thread receives the server's ``state`` messages; ``latest_state`` is the
    newest one (None before the first). When the server revokes control (``revoked``, e.g. the
    lease expired), ``revoked_reason`` says why and the next ``send`` raises a NetworkError
    that gives it.

    Raises (from the constructor):
        NetworkError: The server is unreachable, is not a headset server, or refused the hello
            (the message gives its reason).
    """

    def __init__(self, url: str, token: str, client_name: str = "mirage_drake.vr-client",
                 timeout_s: float = CONNECT_TIMEOUT_S):
        self.url = url
        try:
            self._connection: ClientConnection = connect(
                url, open_timeout=timeout_s, close_timeout=1.0, compression=None,
                max_size=MAX_SERVER_MESSAGE_BYTES, ping_interval=KEEPALIVE_INTERVAL_S,
                ping_timeout=KEEPALIVE_TIMEOUT_S,
                legacy=True)  # A plain connection, closed by close() (websockets 17 API).
        except (OSError, TimeoutError, InvalidHandshake, InvalidURI) as e:
            raise NetworkError(f"Cannot connect to the headset server at {url}: "
                               f"{e or type(e).__name__}.") from e
        try:
            self._connection.send(encode_message(hello_message(token, client_name)))
            reply, error = safe_decode(self._connection.recv(timeout=timeout_s),
                                       MAX_SERVER_MESSAGE_BYTES, SERVER_TYPES)
        except (TimeoutError, ConnectionClosed) as e:
            self._connection.close()
            raise NetworkError(f"The headset server at {url} closed the connection without "
                               f"answering the hello ({type(e).__name__}).") from e
        if error is not None:
            self._connection.close()
            raise NetworkError(f"The server at {url} answered the hello with an invalid "
                               f"message: {error.reason}.")
        if reply["type"] == "refused":
            self._connection.close()
            raise NetworkError(f"The headset server at {url} refused the connection: "
                               f"{reply['reason']}.")
        if reply["type"] != "welcome":
            self._connection.close()
            raise NetworkError(f"The server at {url} answered the hello with a "
                               f"{reply['type']}, not a welcome.")
        self.welcome = reply
        self._seq = 0
        self._lock = threading.Lock()
        self._latest_state: dict | None = None
        self._revoked_reason: str | None = None
        self._receiver = threading.Thread(target=self._Receive, daemon=True,
                                          name="HeadsetClient receiver")
        self._receiver.start()

    @property
    def latest_state(self) -> dict | None:
        with self._lock:
            return self._latest_state

    @property
    def revoked_reason(self) -> str | None:
        """The server's reason when it revoked control (None while in control)."""
        with self._lock:
            return self._revoked_reason

    @property
    def connected(self) -> bool:
        """Whether the connection is still open (False once the server closed it)."""
        return self._receiver.is_alive()

    @property
    def seq(self) -> int:
        """The seq of the last frame sent (0 before the first)."""
        return self._seq

    @property
    def acknowledged(self) -> int:
        """The seq of the newest frame the server said it took (``state``'s ``last_seq``; 0
        before the first)."""
        state = self.latest_state
        return int(state.get("last_seq", 0)) if state is not None else 0

    def send(self, frame: OperatorInput, t: float | None = None) -> int:
        """Sends ``frame`` with the next seq (``t``: client clock, default monotonic time).

        Returns the seq. Raises NetworkError when the connection is closed.
        """
        self._seq += 1
        self.send_raw(encode_message(input_message(
            self._seq, frame, time.monotonic() if t is None else t)))
        return self._seq

    def send_raw(self, data: bytes | str) -> None:
        """Sends bytes as they are (tests send malformed messages this way)."""
        try:
            self._connection.send(data)
        except ConnectionClosed as e:
            self._receiver.join(timeout=REASON_WAIT_S)  # A revoked message may be in flight.
            reason = self.revoked_reason
            if reason is not None:
                raise NetworkError(f"The headset server at {self.url} revoked control: "
                                   f"{reason}; connect again to take control.") from e
            raise NetworkError(f"The headset server at {self.url} closed the connection: "
                               f"{e}.") from e

    def close(self) -> None:
        self._connection.close()
        self._receiver.join(timeout=2.0)

    def __enter__(self) -> HeadsetClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _Receive(self) -> None:
        try:
            for data in self._connection:
                message, error = safe_decode(data, MAX_SERVER_MESSAGE_BYTES, SERVER_TYPES)
                if error is None and message["type"] == "state":
                    with self._lock:
                        self._latest_state = message
                elif error is None and message["type"] == "revoked":
                    with self._lock:
                        self._revoked_reason = message["reason"]
        except ConnectionClosed:
            pass


def recording_frames(path: str | Path, topic: str = "/operator/input"
                     ) -> list[tuple[float, OperatorInput]]:
    """(log time in s, frame) of a recording's topic, in time order."""
    return [(t, decode_operator_input(m)) for t, m in read_recording(path).messages(topic)]


ACK_WAIT_S = 5.0  # s: how long a stream's end waits for the last frame's acknowledgement.


@dataclass(frozen=True)
class StreamReport:
    """What a stream did: frames sent, the newest seq the server acknowledged, seconds."""

    sent: int
    acknowledged: int
    seconds: float


def stream_frames(frames: Iterable[tuple[float, OperatorInput]], url: str, token: str,
                  rate: float | None = None, realtime: bool = True,
                  report: Callable[[StreamReport], None] | None = None,
                  report_period_s: float = 1.0) -> int:
    """Sends (time, frame) pairs with increasing seq; returns how many were sent.

    ``realtime``: frames leave at their time stamps (or every 1/``rate`` s when ``rate`` is
    given); otherwise as fast as possible (the server drops what exceeds its rate cap).
    ``report`` is called about every ``report_period_s`` and once at the end (after waiting
    up to ``ACK_WAIT_S`` for the server to acknowledge the last frame).
    """
    frames = list(frames)
    sent = 0
    with HeadsetClient(url, token) as client:
        start = last_report = time.monotonic()
        t0 = frames[0][0] if frames else 0.0
        for i, (t, frame) in enumerate(frames):
            if realtime:
                due = start + (i / rate if rate else t - t0)
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            client.send(frame)
            sent += 1
            if report is not None and time.monotonic() - last_report >= report_period_s:
                last_report = time.monotonic()
                report(StreamReport(sent, client.acknowledged, last_report - start))
        if report is not None:
            # States come at about 30 Hz; a server that is slow to say so gets a few seconds.
            deadline = time.monotonic() + ACK_WAIT_S
            while client.acknowledged < client.seq and time.monotonic() < deadline:
                time.sleep(0.02)
            report(StreamReport(sent, client.acknowledged, time.monotonic() - start))
    return sent


def stream_recording(path: str | Path, url: str, token: str, rate: float | None = None,
                     realtime: bool = True,
                     report: Callable[[StreamReport], None] | None = None) -> int:
    """Streams a recording's ``/operator/input`` frames to ``url``; returns how many were sent.

    Raises:
        RecordingError: The file cannot be read or has no such topic.
        NetworkError: The server is unreachable, refused the hello, or closed the connection.
    """
    return stream_frames(recording_frames(path), url, token, rate=rate, realtime=realtime,
                         report=report)


def add_vr_client_parser(subparsers) -> argparse.ArgumentParser:
    """Adds ``vr-client`` to the ``mirage`` CLI's subparsers; returns its parser."""
    parser = subparsers.add_parser(
        "vr-client", help="stream a recording's operator input to a headset server")
    parser.add_argument("--replay", required=True, metavar="FILE.mcap",
                        help="session log whose /operator/input frames are sent")
    parser.add_argument("--url", required=True, help="server URL, e.g. ws://127.0.0.1:8765")
    parser.add_argument("--token", required=True, help="the server's shared token")
    parser.add_argument("--rate", type=float, default=None,
                        help="send at this rate (Hz) instead of the recorded time stamps")
    parser.add_argument("--as-fast-as-possible", action="store_true",
                        help="do not pace the frames (the server's rate cap drops the excess)")
    parser.set_defaults(run=run_vr_client)
    return parser


def run_vr_client(args: argparse.Namespace) -> int:
    """The ``vr-client`` command; errors are NetworkError/RecordingError (one line each)."""
    frames = recording_frames(args.replay)
    print(f"vr-client: {len(frames)} frames from {args.replay} to {args.url}", flush=True)

    def report(progress: StreamReport) -> None:
        print(f"  {progress.seconds:6.1f} s: {progress.sent} frames sent, the server has taken "
              f"up to seq {progress.acknowledged}", flush=True)

    sent = stream_frames(frames, args.url, args.token, rate=args.rate,
                         realtime=not args.as_fast_as_possible, report=report)
    print(f"Sent {sent} frames from {args.replay} to {args.url}.")
    return 0
