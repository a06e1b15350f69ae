"""Headset input over the network: the protocol, the server and a reference client.

See docs/headset_protocol.md. The Drake side is
``mirage_drake.systems.network_operator_source.NetworkOperatorSource``.
"""

from mirage_drake.network.protocol import PROTOCOL_VERSION, ProtocolError

__all__ = ["PROTOCOL_VERSION", "ProtocolError"]
