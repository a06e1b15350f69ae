"""The emulator's sockets, as ``_Servers``, a mixin of ``UrEmulator``: listening, a thread per
connection, reading lines, and the serving loops of the dashboard, the gripper (URCap socket,
Modbus RTU over TCP or a pty) and RTDE (the script ports' loop is in ``script``)."""

from __future__ import annotations

import contextlib
import os
import select
import socket
import struct
import threading
import time
from collections.abc import Sequence

from mirage_drake.hardware.emulator.constants import _MAX_PACKET_PAYLOAD, _POLL_S
from mirage_drake.hardware.emulator.dashboard import _dashboard_reply
from mirage_drake.hardware.emulator.gripper import _RTU_GAP_S, _gripper_reply, _modbus_replies
from mirage_drake.hardware.emulator.rtde import _RtdeSession
from mirage_drake.hardware.rtde_protocol import HEADER


class _ProtocolError(Exception):
    """A client sent something that cannot be framed; its connection is dropped."""


class _Servers:
    """UrEmulator's servers: the listeners, the connection threads and each port's loop."""

    # ---------------------------------------------------------------- sockets

    def _listen(self, port: int) -> socket.socket:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((self.host, port))
            listener.listen(8)
        except OSError as exc:
            listener.close()
            raise OSError(exc.errno, f"cannot listen on {self.host}:{port}: {exc.strerror}") \
                from exc
        listener.settimeout(_POLL_S)
        self._listeners.append(listener)
        return listener

    def _close_listeners(self) -> None:
        for listener in self._listeners:
            with contextlib.suppress(OSError):
                listener.close()
        self._listeners = []

    def _shutdown_connections(self, servers: Sequence[str] | None = None) -> int:
        with self._lock:
            connections = [conn for conn, label in self._connections.items()
                           if servers is None or label in servers]
        for conn in connections:
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)
        return len(connections)

    def _spawn(self, target, *args) -> None:
        name = f"UrEmulator-{args[-1]}" if args and isinstance(args[-1], str) else "UrEmulator"
        thread = threading.Thread(target=target, args=args, name=name, daemon=True)
        self._threads.append(thread)
        thread.start()

    def _accept_loop(self, listener: socket.socket, serve, label: str) -> None:
        while not self._stop_event.is_set():
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return  # Closed by stop().
            conn.setblocking(True)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                self._connections[conn] = label
            self._threads = [t for t in self._threads if t.is_alive()]
            self._spawn(self._run_connection, conn, serve, f"{label}-conn")

    def _run_connection(self, conn: socket.socket, serve, label: str) -> None:
        try:
            serve(conn)
        except (OSError, _ProtocolError, struct.error, ValueError, UnicodeDecodeError):
            pass  # A misbehaving or vanished client only loses its own connection.
        finally:
            with self._lock:
                self._connections.pop(conn, None)
                for name in [n for n, owner in self._input_owner.items() if owner == id(conn)]:
                    del self._input_owner[name]
            with contextlib.suppress(OSError):
                conn.close()

    def _lines(self, conn: socket.socket, limit: int = 65536):
        """Yields the lines a client sends (without the newline) until it hangs up."""
        buffer = b""
        while not self._stop_event.is_set():
            readable, _, _ = select.select([conn], [], [], _POLL_S)
            if not readable:
                continue
            data = conn.recv(4096)
            if not data:
                return
            buffer += data
            if len(buffer) > limit:
                raise _ProtocolError("line too long")
            while b"\n" in buffer:
                raw, buffer = buffer.split(b"\n", 1)
                yield raw.decode("utf-8", "replace").rstrip("\r")

    # ---------------------------------------------------------------- dashboard, gripper

    def _serve_dashboard(self, conn: socket.socket) -> None:
        conn.sendall(b"Connected: Universal Robots Dashboard Server\n")
        for line in self._lines(conn):
            answer, hang_up = _dashboard_reply(self, line)
            conn.sendall(answer.encode() + b"\n")
            if hang_up:
                return

    def _serve_gripper(self, conn: socket.socket) -> None:
        for line in self._lines(conn, limit=4096):
            conn.sendall(_gripper_reply(self, line))

    def _serve_rs485(self, conn: socket.socket) -> None:
        self._serve_modbus(conn, lambda: conn.recv(4096), conn.sendall)

    def _serve_pty(self, master: int, slave: int, label: str) -> None:
        try:  # The slave end stays open here, so a client's close is no EOF (EIO) for us.
            self._serve_modbus(master, lambda: os.read(master, 4096),
                               lambda data: os.write(master, data))
        except OSError:
            pass
        finally:
            os.close(master)
            os.close(slave)

    def _serve_modbus(self, stream, read, write) -> None:
        """Answers the RTU frames read from a byte stream (select()-able) until it ends."""
        buffer, last = b"", time.monotonic()
        while not self._stop_event.is_set():
            readable, _, _ = select.select([stream], [], [], _RTU_GAP_S / 5 if buffer else _POLL_S)
            now = time.monotonic()
            if readable:
                data = read()
                if not data:
                    return
                buffer, last = buffer + data, now
            buffer, replies = _modbus_replies(self, buffer, quiet=now - last >= _RTU_GAP_S)
            for reply in replies:
                write(reply)

    # ---------------------------------------------------------------- RTDE

    def _serve_rtde(self, conn: socket.socket) -> None:
        session = _RtdeSession(self, conn)
        buffer = bytearray()
        while not self._stop_event.is_set():
            now = time.monotonic()
            timeout = _POLL_S
            if session.streaming:
                timeout = min(timeout, max(0.0, session.next_send - now))
            if session.delayed:
                timeout = min(timeout, max(0.0, session.delayed[0][0] - now))
            readable, _, _ = select.select([conn], [], [], timeout)
            if readable:
                data = conn.recv(65536)
                if not data:
                    return
                buffer += data
                while len(buffer) >= HEADER.size:
                    size, command = HEADER.unpack_from(buffer)
                    if size < HEADER.size or size - HEADER.size > _MAX_PACKET_PAYLOAD:
                        raise _ProtocolError(f"bad packet size {size}")
                    if len(buffer) < size:
                        break
                    payload = bytes(buffer[HEADER.size:size])
                    del buffer[:size]
                    session.handle(command, payload)
            session.send_due()
            if session.streaming and time.monotonic() >= session.next_send:
                session.send_data()
