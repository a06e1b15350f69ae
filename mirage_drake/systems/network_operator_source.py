"""NetworkOperatorSource: operator input streamed by a headset over a WebSocket."""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from mirage_drake.core.errors import NetworkError
from mirage_drake.core.immutable import Immutable
from mirage_drake.core.operator_input import OperatorInput
from mirage_drake.network.protocol import state_message
from mirage_drake.network.server import (
    DEFAULT_CONTROL_LEASE_S,
    DEFAULT_KEEPALIVE_INTERVAL_S,
    DEFAULT_KEEPALIVE_TIMEOUT_S,
    HELLO_TIMEOUT_S,
    HeadsetServer,
)


@dataclass(frozen=True)
class _Sampled(Immutable):
    """What the last sample found in the server's slot (kept by identity, never copied)."""

    received: object = None
    stale: bool = True


class NetworkOperatorSource(LeafSystem):
    """Serves the headset protocol (docs/headset_protocol.md) and samples the latest frame.

    A background thread runs a ``HeadsetServer``; every valid frame it receives replaces the
    latest one in a thread-safe slot. A periodic unrestricted update (every ``period``, by
    default the 2 ms control period, and one at initialization) copies a new frame from that
    slot into the Context, stamped with the simulation time, so every output is a pure
    function of state and the newest frame reaches the control chain at the next control tick
    (the headset's own 72-90 Hz sets how often there is a new one). A tick without a new frame
    keeps the same frame object, which tells the mapping there is nothing new.

    Stale stream: when no valid frame arrived for ``stale_after_s`` of *wall* time (the server
    is live, so a network stall is measured on the clock the network runs on), or the client
    disconnected, the source outputs the last frame with ``grip`` and ``button_a`` False, so
    the clutch disengages and the robot holds. Before the first frame it outputs
    ``OperatorInput(tracking_valid=False)``, released.

    Control lease: a controlling client that sends no valid frame for ``control_lease_s`` (wall
    time) is sent a ``revoked`` message and closed, so a silent or half-open headset cannot
    keep others out; the grip is released as for any disconnect. WebSocket keepalive pings
    close a link whose peer is gone.

    Dropped, never output: duplicate or out-of-order frames (seq <= the last seq), malformed,
    oversized, wrong-version, non-finite or out-of-range messages, and messages beyond the
    rate cap; each is counted (``packets_dropped``) and logged (rate-limited).

    State back to the headset: a periodic publish event (``state_period``) sends a ``state``
    message with whichever of the inputs below are connected (an unconnected one is left out).
    In ``MakeTeleopDiagram`` they are connected by name.

    Ports:
        input ``position_measured`` (6, rad): the arm's joints, sent as ``joint_positions``.
        input ``gripper_position_measured`` (1, m): sent as ``gripper_opening``.
        input ``supervised`` (1): the mode (1 while a supervised grasp runs).
        input ``prompt`` (abstract str): a line for the headset to show.
        output ``operator_input`` (OperatorInput): abstract state.
        output ``packets_dropped`` (1): messages dropped since the server started.
        output ``stale`` (1): 1 while the stream is stale (or never started).
        output ``connected`` (1): 1 while a controlling client is connected.

    Call ``Close()`` to stop the server before the program ends (it is also stopped when the
    system is collected).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, token: str,
                 stale_after_s: float = 0.25, max_message_bytes: int = 4096,
                 max_rate_hz: float = 200.0, period: float = 0.002,
                 state_period: float = 1.0 / 30.0,
                 control_lease_s: float = DEFAULT_CONTROL_LEASE_S,
                 keepalive_interval_s: float = DEFAULT_KEEPALIVE_INTERVAL_S,
                 keepalive_timeout_s: float = DEFAULT_KEEPALIVE_TIMEOUT_S,
                 hello_timeout_s: float = HELLO_TIMEOUT_S):
        """
        Args:
            host: Interface to bind (127.0.0.1: this machine only).
            port: TCP port; 0 picks a free one (read it from ``port``).
            token: Shared secret the client's hello must carry.
            stale_after_s: Wall seconds without a valid frame after which the grip is released.
            max_message_bytes: Larger messages are dropped and counted.
            max_rate_hz: Messages beyond this rate are dropped and counted.
            period: Sampling period of the latest frame (s, simulation time; the control
                period, so a frame waits at most one tick).
            state_period: Period of the state messages sent back (s, simulation time).
            control_lease_s: Wall seconds without a valid frame after which the controlling
                client loses control and is closed (> 0; default 3 s).
            keepalive_interval_s: Wall seconds between WebSocket keepalive pings (> 0).
            keepalive_timeout_s: Wall seconds to wait for a pong before the link is closed as
                dead (> 0).
            hello_timeout_s: Wall seconds a new connection has for its handshake and its
                hello (> 0; default 2 s).

        Raises:
            NetworkError: Bad arguments, or the port cannot be bound.
        """
        super().__init__()
        if not (stale_after_s > 0 and period > 0 and state_period > 0):
            raise NetworkError(
                "NetworkOperatorSource: stale_after_s, period and state_period must be "
                f"positive; got {stale_after_s}, {period}, {state_period}.")
        self._stale_after_s = float(stale_after_s)
        self._server = HeadsetServer(host, port, token=token,
                                     max_message_bytes=max_message_bytes,
                                     max_rate_hz=max_rate_hz, stale_after_s=stale_after_s,
                                     state_rate_hz=1.0 / state_period,
                                     control_lease_s=control_lease_s,
                                     keepalive_interval_s=keepalive_interval_s,
                                     keepalive_timeout_s=keepalive_timeout_s,
                                     hello_timeout_s=hello_timeout_s)
        self._finalizer = weakref.finalize(self, self._server.Close)
        self.period = period  # s, how often the latest frame is sampled.
        # The last slot content sampled and whether it was stale: a tick that finds the same
        # one keeps the same frame object.
        self._received_state = self.DeclareAbstractState(AbstractValue.Make(_Sampled()))
        self._frame_state = self.DeclareAbstractState(
            AbstractValue.Make(OperatorInput(tracking_valid=False)))
        self._dropped_state = self.DeclareDiscreteState(1)
        self._stale_state = self.DeclareDiscreteState([1.0])
        self._connected_state = self.DeclareDiscreteState(1)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Sample)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._Sample)
        self.DeclarePeriodicPublishEvent(state_period, 0.0, self._PublishState)

        self._position_port = self.DeclareVectorInputPort("position_measured", 6)
        self._gripper_port = self.DeclareVectorInputPort("gripper_position_measured", 1)
        self._supervised_port = self.DeclareVectorInputPort("supervised", 1)
        self._prompt_port = self.DeclareAbstractInputPort("prompt", AbstractValue.Make(""))
        self._operator_input_port = self.DeclareStateOutputPort("operator_input",
                                                                self._frame_state)
        self._dropped_port = self.DeclareStateOutputPort("packets_dropped", self._dropped_state)
        self._stale_port = self.DeclareStateOutputPort("stale", self._stale_state)
        self._connected_port = self.DeclareStateOutputPort("connected", self._connected_state)

    @property
    def port(self) -> int:
        """The bound TCP port."""
        return self._server.port

    @property
    def url(self) -> str:
        """The ``ws://host:port`` URL a client connects to."""
        return self._server.url

    @property
    def server(self) -> HeadsetServer:
        """The server (drop counts by reason, connection state)."""
        return self._server

    def get_operator_input_output_port(self):
        return self._operator_input_port

    def get_packets_dropped_output_port(self):
        return self._dropped_port

    def get_stale_output_port(self):
        return self._stale_port

    def get_connected_output_port(self):
        return self._connected_port

    def Close(self) -> None:
        """Stops the server and closes its connections; idempotent."""
        self._finalizer()

    def _Sample(self, context, state) -> None:
        # Reads the outside world (the server's slot) in an event, as a sampler must.
        received = self._server.Latest()
        connected = self._server.IsConnected()
        now = time.monotonic()
        t = context.get_time()
        if received is None:
            frame, stale = OperatorInput(time=t, tracking_valid=False), True
        else:
            stale = (not connected or received.connection_id != self._server.ControllerId()
                     or now - received.arrival_s > self._stale_after_s)
            frame = received.frame.evolve(time=t)
            if stale:
                frame = frame.evolve(grip=False, button_a=False)
        last = context.get_abstract_state(int(self._received_state)).get_value()
        if received is not None and received is last.received and stale == last.stale:
            frame = context.get_abstract_state(int(self._frame_state)).get_value()  # Same frame.
        state.get_mutable_abstract_state(int(self._received_state)).set_value(
            _Sampled(received, stale))
        state.get_mutable_abstract_state(int(self._frame_state)).set_value(frame)
        state.get_mutable_discrete_state(int(self._dropped_state)).SetAtIndex(
            0, float(self._server.PacketsDropped()))
        state.get_mutable_discrete_state(int(self._stale_state)).SetAtIndex(0, float(stale))
        state.get_mutable_discrete_state(int(self._connected_state)).SetAtIndex(
            0, float(connected))

    def _PublishState(self, context) -> None:
        if not self._server.IsConnected():
            return

        def value(port):
            return np.array(port.Eval(context)) if port.HasValue(context) else None

        joints = value(self._position_port)
        gripper = value(self._gripper_port)
        supervised = value(self._supervised_port)
        prompt = self._prompt_port.Eval(context) if self._prompt_port.HasValue(context) else ""
        latest = self._server.Latest()  # The controller's newest valid frame: its ack.
        acked = (latest.seq if latest is not None
                 and latest.connection_id == self._server.ControllerId() else None)
        self._server.PublishState(state_message(
            context.get_time(), joint_positions=joints,
            gripper_opening=None if gripper is None else float(gripper[0]),
            supervised=None if supervised is None else float(supervised[0]),
            prompt=str(prompt), last_seq=acked))
