"""Every use of viser's private API, in one place (viser 1.1.1, pinned in pyproject.toml).

viser has no public hooks for what the lecture hall needs: budgeting what a viewer sends before it
is deserialised, checking the Origin of a websocket handshake, measuring and bounding what is
queued for one viewer, closing one viewer, and streaming a download a chunk at a time. These
helpers reach into viser (and the websockets server it starts) for that; nothing else in the app
imports a private name of viser.

Updating viser: read viser/infra/_infra.py of the new version and check, for each helper below,
that the name it uses still exists and means the same: `_infra._message_consumer(websocket,
handle_message, message_class)`; `_infra` calling `websockets.asyncio.server.serve(...,
process_request=...)` inside `ViserServer(...)`; `WebsockServer._live_connections`,
`._background_event_loop`; `ClientHandle._websock_connection` with `.get_message_buffer()`
(`.done`, `.buffer_lock`, `.message_from_id`) and `.queue_message`; `viser._messages`'
FileTransferStartDownload / FileTransferPart. Then change VISER_PINNED.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import http
import secrets
import struct
import threading
import traceback
from collections.abc import Callable

import viser

VISER_PINNED = "1.1.1"
if viser.__version__ != VISER_PINNED:
    raise ImportError(
        f"blindgrasp uses viser {VISER_PINNED}'s private API (app/web/viser_private.py) but viser "
        f"{viser.__version__} is installed: install viser=={VISER_PINNED}, or check every helper in "
        "app/web/viser_private.py against the new viser/infra/_infra.py and then change VISER_PINNED"
    )

import websockets.asyncio.server as ws_server  # noqa: E402  (after the version check, on purpose)
from viser import _messages  # noqa: E402
from viser.infra import _infra  # noqa: E402

FileTransferStartDownload = _messages.FileTransferStartDownload
FileTransferPart = _messages.FileTransferPart
SIOCOUTQ = 0x5411  # Linux: bytes in a socket's send queue not yet acknowledged by the peer


# -- what a viewer sends --------------------------------------------------------------------------------
def install_message_consumer(make_consumer: Callable) -> None:
    """Replace the loop viser reads every connection's frames with (process-wide, idempotent).

    make_consumer(original) returns an `async def consumer(websocket, handle_message,
    message_class)` with the signature of viser's `_infra._message_consumer`."""
    if getattr(_infra._message_consumer, "blindgrasp", False):
        return
    consumer = make_consumer(_infra._message_consumer)
    consumer.blindgrasp = True
    _infra._message_consumer = consumer


# -- the handshake --------------------------------------------------------------------------------------
_serve_lock = threading.Lock()


@contextlib.contextmanager
def checked_handshakes(check: Callable[[object, object], tuple[int, str] | None], servers: list):
    """Inside: a `viser.ViserServer(...)` constructed here checks every websocket handshake.

    check(connection, request) returns None to let the handshake go on, or (HTTP status, text) to
    refuse it before viser sees the connection. viser starts its websockets server on its own
    thread while `ViserServer.__init__` waits for it, so wrapping `serve` for the duration of the
    construction reaches exactly that one server; its websockets `Server` is appended to
    `servers` (its `.connections` are the live connections)."""
    original = ws_server.serve

    def serve(handler, *args, **kwargs):
        theirs = kwargs.get("process_request")

        def process_request(connection, request):
            if request.headers.get("Upgrade", "").lower() == "websocket":
                refusal = check(connection, request)
                if refusal is not None:
                    status, text = refusal
                    return connection.respond(http.HTTPStatus(status), text + "\n")
            return theirs(connection, request) if theirs is not None else None

        kwargs["process_request"] = process_request
        made = original(handler, *args, **kwargs)
        servers.append(made.server)
        return made

    with _serve_lock:
        ws_server.serve = serve
        try:
            yield
        finally:
            ws_server.serve = original


# -- one viewer's connection ------------------------------------------------------------------------------
def live_connection(server: viser.ViserServer, client_id: int):
    return server._websock_server._live_connections.get(client_id)


def close_client(server: viser.ViserServer, client_id: int, reason: str, delay: float = 0.0) -> None:
    """Close one viewer's websocket (code 1008, `reason`) after `delay` seconds."""
    ws = server._websock_server
    connection = ws._live_connections.get(client_id)
    loop = ws._background_event_loop
    if connection is None or loop is None:
        return

    def close() -> None:
        asyncio.ensure_future(connection.close(1008, reason))

    with contextlib.suppress(RuntimeError):  # the loop closed meanwhile: the server is stopping
        loop.call_soon_threadsafe(lambda: loop.call_later(delay, close))


def abort_connection(server: viser.ViserServer, connection) -> None:
    """Drop a connection at once, without a closing handshake (its send queue is full: a close
    frame would wait behind it); viser then tears the viewer down as after any disconnect."""
    loop = server._websock_server._background_event_loop
    with contextlib.suppress(RuntimeError):
        loop.call_soon_threadsafe(connection.transport.abort)


def queued_bytes(connection) -> int:
    """What is queued towards one viewer and not yet taken by it [bytes]: the transport's write
    buffer and the kernel's send queue (a viewer that stops reading fills both)."""
    transport = connection.transport
    if transport is None or transport.is_closing():
        return 0
    total = transport.get_write_buffer_size()
    sock = transport.get_extra_info("socket")
    if sock is not None:
        with contextlib.suppress(OSError, ValueError):
            total += struct.unpack("i", fcntl.ioctl(sock.fileno(), SIOCOUTQ, b"\0\0\0\0"))[0]
    return total


def removed(handle) -> bool:
    """A scene node's handle was removed already (a second remove() would warn)."""
    return handle._impl.removed


def client_gone(client: viser.ClientHandle) -> bool:
    """The viewer has left (its connection is closed): nothing more is sent to it."""
    return client._websock_connection.get_message_buffer().done


def queue_message(client: viser.ClientHandle, message) -> None:
    client._websock_connection.queue_message(message)


def pending_parts(client: viser.ClientHandle, transfer_uuid: str) -> int:
    """Download parts of this transfer queued for the viewer and not yet sent."""
    buffer = client._websock_connection.get_message_buffer()
    with buffer.buffer_lock:
        return sum(
            1
            for m in buffer.message_from_id.values()
            if isinstance(m, FileTransferPart) and m.transfer_uuid == transfer_uuid
        )


# -- a viewer's render: its page has drawn what was sent before -------------------------------------------
def when_drawn(client: viser.ClientHandle, done: Callable[[bool], None], timeout: float) -> None:
    """Ask one viewer for a tiny render, on the event loop (call it there): done(True) once it
    answers (a page answers after drawing every scene message sent before the request), done(False)
    after `timeout` s. viser's own get_render blocks a thread and queues its request from there."""
    loop = asyncio.get_running_loop()
    connection = client._websock_connection
    uuid = secrets.token_hex(16)
    finished = False

    def finish(ok: bool) -> None:
        nonlocal finished
        if finished:
            return
        finished = True
        with contextlib.suppress(ValueError):  # removed already
            connection.unregister_handler(_messages.GetRenderResponseMessage, answered)
        done(ok)

    def answered(client_id: int, message) -> None:
        if message.render_uuid == uuid:
            finish(True)

    connection.register_handler(_messages.GetRenderResponseMessage, answered)
    camera = client.camera
    connection.queue_message(
        _messages.GetRenderRequestMessage(
            "image/jpeg",
            height=8,
            width=8,
            quality=80,
            position=tuple(float(v) for v in camera.position),
            wxyz=tuple(float(v) for v in camera.wxyz),
            fov=float(camera.fov),
            render_uuid=uuid,
        )
    )
    client.flush()
    loop.call_later(timeout, finish, False)


# -- the check that every write is on the event loop ------------------------------------------------------
_checked: dict[int, int] = {}  # id of a checked server's event loop -> the ident of its thread
_violations: list[str] = []  # what was written from another thread, with where (newest last)
_check_lock = threading.Lock()  # _checked and _violations: any thread writes to viser


def check_writes(server: viser.ViserServer, thread_id: int) -> None:
    """From now on, note every message one of this server's buffers takes from a thread other than
    its event loop's (the tests turn this on for every app; `write_violations()` reads them)."""
    from viser.infra import _async_message_buffer

    buffer_class = _async_message_buffer.AsyncMessageBuffer
    with _check_lock:
        _checked[id(server.get_event_loop())] = thread_id
        if getattr(buffer_class.push, "blindgrasp", False):
            return
        original = buffer_class.push

        def push(self, message) -> None:
            owner = _checked.get(id(self.event_loop))
            if owner is not None and threading.get_ident() != owner:
                where = "".join(traceback.format_stack(limit=12)[:-1])
                with _check_lock:
                    _violations.append(
                        f"{type(message).__name__} written from thread {threading.current_thread().name!r}:\n{where}"
                    )
            original(self, message)

        push.blindgrasp = True
        buffer_class.push = push


def uncheck_writes(server: viser.ViserServer) -> None:
    """Stop checking this server (before it stops: its teardown writes from the caller's thread)."""
    with _check_lock:
        _checked.pop(id(server.get_event_loop()), None)


def write_violations(clear: bool = True) -> list[str]:
    with _check_lock:
        out = list(_violations)
        if clear:
            _violations.clear()
    return out
