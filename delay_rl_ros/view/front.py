"""``SubprotocolFront``: the view's public port, which accepts the Foxglove WebSocket protocol
under its original subprotocol name as well as the SDK's. ROS-free.

``foxglove-sdk`` 0.30.3 accepts only ``foxglove.sdk.v1`` and ``foxglove.sdk.v1.1``: its
handshake (``rust/foxglove/src/websocket/handshake.rs`` in the wheel's source) compares the
offered names with these two constants and answers anything else with HTTP 400, and
``start_server`` has no option to change that. Clients written to the published specification
(``foxglove/ws-protocol``'s ``docs/spec.md``), ``@foxglove/ws-protocol``'s own
``FoxgloveClient`` and Lichtblick before December 2025 offer only ``foxglove.websocket.v1``,
whose messages are those of ``foxglove.sdk.v1``.

So the SDK's server listens on an ephemeral loopback port and this front on the public one. Per
connection the front does two WebSocket handshakes with the ``websockets`` package's sans-I/O
protocol objects (they check the request, compute ``Sec-WebSocket-Accept`` and pick the name):
the client's, answered with the first of :data:`SUBPROTOCOLS` it offered, and its own with the
SDK, offering the SDK's name for the same messages. After that it copies bytes both ways
unchanged: neither handshake negotiates an extension, so the WebSocket frames of one connection
are valid on the other, and the SDK talks to each client frame for frame (pings, close codes,
its per-client queue). A slow client stops the front reading its SDK connection, so the SDK's
queue for that client fills and drops its oldest messages, as with a direct connection.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import threading

from websockets.client import ClientProtocol
from websockets.http11 import Request, Response
from websockets.server import ServerProtocol
from websockets.uri import parse_uri

#: Names a client may offer, best first, and the SDK's name for the same messages.
SUBPROTOCOLS = {"foxglove.sdk.v1.1": "foxglove.sdk.v1.1", "foxglove.sdk.v1": "foxglove.sdk.v1",
                "foxglove.websocket.v1": "foxglove.sdk.v1"}
HANDSHAKE_TIMEOUT = 10.0  # [s] for a client's request and for the SDK's answer
HEADER_LIMIT = 64 * 1024  # [bytes] of an HTTP handshake's header block
CHUNK = 64 * 1024  # [bytes] copied at a time
_log = logging.getLogger(__name__)


class SubprotocolFront:
    """Listen on ``host:port`` (0: any free port) and forward each WebSocket connection to the
    SDK's server on ``127.0.0.1:backend_port``. Raises ``OSError`` when the port cannot be bound.

    Runs an asyncio loop in its own daemon thread; :meth:`close` stops it and drops the
    connections."""

    def __init__(self, host: str, port: int, backend_port: int) -> None:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                                    flags=socket.AI_PASSIVE)[0][0]
        self._socket = socket.create_server((host, port), family=family)
        self.port: int = self._socket.getsockname()[1]
        self.backend_port = backend_port
        self._loop = asyncio.new_event_loop()
        self._connections: set[asyncio.Task] = set()
        started = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(started,),
                                        name="foxglove-front", daemon=True)
        self._thread.start()
        started.wait()

    def _run(self, started: threading.Event) -> None:
        asyncio.set_event_loop(self._loop)
        self._server = self._loop.run_until_complete(asyncio.start_server(
            self._accept, sock=self._socket, limit=HEADER_LIMIT))
        started.set()
        self._loop.run_forever()
        self._loop.close()

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        self._connections.add(task)
        try:
            await self._serve(reader, writer)
        except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, TimeoutError):
            pass  # the client went away or sent no valid request in time: nothing to answer
        except Exception as exc:  # noqa: BLE001 - one connection's failure, never the view's
            _log.warning("dropped a connection: %s: %s", type(exc).__name__, exc)
        finally:
            self._connections.discard(task)
            writer.close()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        client = ServerProtocol(subprotocols=list(SUBPROTOCOLS))
        async with asyncio.timeout(HANDSHAKE_TIMEOUT):
            client.receive_data(await reader.readuntil(b"\r\n\r\n"))
        request = next((e for e in client.events_received() if isinstance(e, Request)), None)
        if request is None:  # not an HTTP request: the library's answer, if any, then close
            writer.writelines(client.data_to_send())
            return
        response = client.accept(request)
        backend = None
        if response.status_code == 101:
            backend = await self._open_backend(request.path, SUBPROTOCOLS[client.subprotocol])
            if backend is None:
                response = client.reject(503, "The Foxglove server behind this port does not "
                                              "answer.\n")
        client.send_response(response)
        writer.writelines(client.data_to_send())
        await writer.drain()
        if backend is None:
            return
        backend_reader, backend_writer = backend
        try:
            await asyncio.gather(_copy(reader, backend_writer), _copy(backend_reader, writer))
        finally:
            backend_writer.close()

    async def _open_backend(self, path: str, subprotocol: str) -> tuple[
            asyncio.StreamReader, asyncio.StreamWriter] | None:
        """A connection to the SDK's server that completed its handshake under
        ``subprotocol``, or None when the SDK refused it or does not answer."""
        sdk = ClientProtocol(parse_uri(f"ws://127.0.0.1:{self.backend_port}{path}"),
                             subprotocols=[subprotocol])
        writer = None
        try:
            async with asyncio.timeout(HANDSHAKE_TIMEOUT):
                reader, writer = await asyncio.open_connection("127.0.0.1", self.backend_port,
                                                               limit=HEADER_LIMIT)
                sdk.send_request(sdk.connect())
                writer.writelines(sdk.data_to_send())
                # only the header block: what follows it is the SDK's first frames
                sdk.receive_data(await reader.readuntil(b"\r\n\r\n"))
            answer = next((e for e in sdk.events_received() if isinstance(e, Response)), None)
            if answer is not None and sdk.handshake_exc is None and sdk.subprotocol == subprotocol:
                return reader, writer
        except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, TimeoutError):
            pass
        if writer is not None:
            writer.close()
        return None

    def close(self) -> None:
        """Stop listening, drop every connection and end the thread."""
        async def stop() -> None:
            self._server.close()
            for task in list(self._connections):
                task.cancel()
            await asyncio.gather(*self._connections, return_exceptions=True)

        if self._loop.is_running():
            with contextlib.suppress(TimeoutError):
                asyncio.run_coroutine_threadsafe(stop(), self._loop).result(5)
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5)


async def _copy(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    """Bytes from ``reader`` to ``writer`` until either side closes; then close ``writer``
    (which ends the copy the other way too)."""
    try:
        while data := await reader.read(CHUNK):
            writer.write(data)
            await writer.drain()  # a slow peer: stop reading until it took what it has
    except OSError:
        pass
    finally:
        writer.close()

