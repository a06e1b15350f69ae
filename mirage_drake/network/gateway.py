"""HttpsHeadsetGateway: the headset page, the headset protocol and the scene on one HTTPS port.

A headset on the LAN (no ``adb reverse``) needs HTTPS for WebXR, and an HTTPS page may open only
``wss://`` websockets; neither Drake's Meshcat (``MeshcatParams`` has no TLS) nor the headset
server speaks TLS. The gateway does, with a certificate the user makes: on one port it serves
the page and Drake's viewer over HTTPS and relays two websocket paths to the local servers:

- ``wss://HOST:PORT/headset`` -> the headset server (``ws://127.0.0.1:P``), message by message;
- ``wss://HOST:PORT/meshcat`` -> Drake's Meshcat (``ws://localhost:7000``).

So the headset server and Meshcat stay bound to this machine, and the token crosses the network
encrypted. The relay adds a hop on this machine; the protocol and its checks are unchanged (the
headset server still sees every hello and frame, and the relay's own keepalive pings close a
dead link from the headset).
"""

from __future__ import annotations

import logging
import ssl
import threading
from http import HTTPStatus

from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.http11 import Request, Response
from websockets.sync.client import connect
from websockets.sync.server import Server, ServerConnection, serve

from mirage_drake.core.errors import NetworkError
from mirage_drake.network.server import HeadsetPageFiles, HeadsetPageQuery

LOGGER = logging.getLogger(__name__)
HEADSET_PATH = "/headset"
MESHCAT_PATH = "/meshcat"


class HttpsHeadsetGateway:
    """Serves the headset page over HTTPS and relays ``/headset`` and ``/meshcat`` (wss).

    Args:
        headset_url: The headset server (``NetworkOperatorSource.url``).
        meshcat_url: Drake's Meshcat (``meshcat.web_url()``).
        certfile: The certificate (PEM) for this machine's address.
        keyfile: Its private key (PEM).
        host: Interface to listen on (``0.0.0.0``: the LAN).
        port: TCP port; 0 picks a free one.

    Raises:
        NetworkError: The certificate or key cannot be loaded, or the address cannot be bound.
    """

    def __init__(self, headset_url: str, meshcat_url: str, *, certfile: str, keyfile: str,
                 host: str = "0.0.0.0", port: int = 0):
        context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        try:
            context.load_cert_chain(certfile, keyfile)
        except (OSError, ssl.SSLError) as e:
            raise NetworkError(f"Cannot load the certificate {certfile} and key {keyfile}: {e}. "
                               "Make them as the README says (openssl req -x509 ...).") from e
        self._files = HeadsetPageFiles()
        self._upstream = {HEADSET_PATH: headset_url,
                          MESHCAT_PATH: meshcat_url.rstrip("/").replace("http", "ws", 1)}
        try:
            self._server: Server = serve(
                self._Relay, host, port, ssl=context, compression=None, max_size=None,
                process_request=self._ServeFile, logger=logging.getLogger(f"{__name__}.ws"))
        except OSError as e:
            raise NetworkError(f"Cannot serve HTTPS on {host}:{port}: {e}.") from e
        self._host, self._port = self._server.socket.getsockname()[:2]
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True,
                                        name=f"HttpsHeadsetGateway :{self._port}")
        self._thread.start()

    @property
    def port(self) -> int:
        """The bound TCP port."""
        return self._port

    def page_url(self, address: str, token: str = "", *, eye=None, target=None) -> str:
        """The page's URL for a headset that reaches this machine at ``address`` (the name or
        IP address the certificate is for): its websockets are this gateway's paths."""
        base = f"https://{address}:{self._port}"
        query = HeadsetPageQuery(f"wss://{address}:{self._port}{HEADSET_PATH}", token,
                                 f"{base}{MESHCAT_PATH}", eye, target)
        return f"{base}/?{query}"

    def Close(self) -> None:
        """Stops serving and closes every relayed connection."""
        self._server.shutdown()
        self._thread.join(timeout=5.0)

    def _ServeFile(self, connection: ServerConnection, request: Request) -> Response | None:
        path = request.path.split("?")[0]
        if path in self._upstream and "upgrade" in request.headers.get("Connection", "").lower():
            return None  # A websocket: the handshake goes on, then _Relay.
        found = self._files.get(path)
        if found is None:
            return connection.respond(HTTPStatus.NOT_FOUND, "Not found\n")
        body, content_type = found
        return Response(200, "OK", Headers([("Content-Type", content_type),
                                            ("Content-Length", str(len(body))),
                                            ("Cache-Control", "no-store")]), body)

    def _Relay(self, connection: ServerConnection) -> None:
        url = self._upstream[connection.request.path.split("?")[0]]
        try:
            with connect(url, compression=None, max_size=None, open_timeout=5.0) as upstream:
                back = threading.Thread(target=_Pump, args=(upstream, connection), daemon=True,
                                        name=f"gateway {url} -> client")
                back.start()
                _Pump(connection, upstream)
                back.join(timeout=5.0)
        except (OSError, InvalidHandshake, InvalidURI, TimeoutError) as e:
            LOGGER.warning("gateway: cannot reach %s: %s", url, e)
            connection.close(code=1011, reason="upstream unreachable")


def _Pump(source, destination) -> None:
    """Copies messages from ``source`` to ``destination`` until either closes, then closes the
    other with the same code."""
    try:
        for message in source:
            destination.send(message)
    except ConnectionClosed:
        pass
    finally:
        code = source.close_code or 1000
        try:
            destination.close(code=code if code in (1000, 1001, 1008, 1011) else 1000,
                              reason=source.close_reason or "")
        except ConnectionClosed:
            pass
