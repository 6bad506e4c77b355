"""A minimal Python client of viser's websocket protocol, for headless tests and the bench.

Server -> client frames: [8 B msgpack size][8 B zstd size][zstd msgpack][padding][buffers];
client -> server: one msgpack dict per message, with its class name under "type".
"""

from __future__ import annotations

import contextlib
import threading
import time

import msgspec
import viser
import zstandard
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

WAIT_S = 60.0  # a condition's default time to come true: long enough for a loaded 2-core machine (it
# returns as soon as the condition holds: a passing wait costs what it takes, a failing one this long)


def wait_until(predicate, timeout: float = WAIT_S, poll: float = 0.05) -> bool:
    """Poll predicate() until it holds or timeout seconds pass (the tests and the bench share it)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(poll)
    return bool(predicate())


def _blank_jpeg() -> bytes:
    import imageio.v3 as iio
    import numpy as np

    return iio.imwrite("<bytes>", np.zeros((8, 8, 3), dtype=np.uint8), extension=".jpeg")


class ViserTestClient:
    def __init__(self, port: int, read: bool = True, host: str = "127.0.0.1", origin: str | None = None) -> None:
        """read=False: a stalled viewer that never reads what the server sends; origin: the Origin
        header a browser would send (the page's origin; None sends none, as a script may)."""
        self.ws = connect(
            f"ws://{host}:{port}",
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
            open_timeout=WAIT_S,
            max_queue=1 if not read else 16,
            origin=origin,
            # No keepalive pings (a browser's viser client sends none): on a loaded machine an
            # unanswered ping would close the connection from this side, which is not what is tested.
            ping_interval=None,
        )
        self.messages: list[dict] = []
        self.error: Exception | None = None  # why reading stopped, if not a closed connection
        self.bytes_received = 0
        self._lock = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._read, daemon=True)
        if read:
            self._thread.start()
        # viser counts a client as connected (GUI callbacks get a client) after its first camera.
        self.send(
            "ViewerCameraMessage",
            wxyz=[1.0, 0.0, 0.0, 0.0],
            position=[0.15, 0.15, 0.15],
            fov=1.0,
            near=0.01,
            far=10.0,
            image_height=480,
            image_width=640,
            look_at=[0.0, 0.02, 0.08],
            up_direction=[0.0, 0.0, 1.0],
        )

    def _read(self) -> None:
        zstd = zstandard.ZstdDecompressor()
        try:
            for frame in self.ws:
                if not isinstance(frame, bytes):
                    continue
                size = int.from_bytes(frame[:8], "little")
                csize = int.from_bytes(frame[8:16], "little")
                inner = msgspec.msgpack.decode(zstd.decompress(frame[16 : 16 + csize], max_output_size=size))
                with self._lock:
                    self.bytes_received += len(frame)
                    self.messages.extend(inner["messages"])
                for m in inner["messages"]:  # answered as a page does once it has drawn (the server waits for one)
                    if m.get("type") == "GetRenderRequestMessage":
                        self.send("GetRenderResponseMessage", payload=_blank_jpeg(), render_uuid=m["render_uuid"])
        except ConnectionClosed:  # the server closed it, or this client did: the end of its reading
            pass
        except Exception as exc:  # a frame this client cannot read: kept for the test to see
            self.error = exc
        finally:
            self._closed = True

    def send(self, type_name: str, **fields) -> None:
        self.ws.send(msgspec.msgpack.encode({"type": type_name, **fields}))

    def send_raw(self, payload: bytes) -> None:
        self.ws.send(payload)

    def owner(self, name: str, timeout: float = WAIT_S) -> str:
        """The owner of the scene node `name` as this viewer received it ("" server-scoped, the
        viewer's id for its own nodes): interaction messages echo it, as the browser does."""

        def find():
            with self._lock:
                for m in reversed(self.messages):
                    if m.get("type", "").endswith("Message") and m.get("name") == name and "props" in m:
                        return m.get("owner", "")
            return None

        wait_until(lambda: find() is not None, timeout)
        return find() or ""

    def drag_target(
        self, position, wxyz=(1.0, 0.0, 0.0, 0.0), name: str = "/target", end: bool = True, start: bool = True
    ) -> None:
        owner = self.owner(name)
        if start:
            self.send("TransformControlsDragStartMessage", name=name, owner=owner)
        self.send(
            "TransformControlsUpdateMessage",
            name=name,
            wxyz=[float(v) for v in wxyz],
            position=[float(v) for v in position],
            owner=owner,
        )
        if end:
            self.send("TransformControlsDragEndMessage", name=name, owner=owner)

    def click(self, uuid: str) -> None:
        self.send("GuiUpdateMessage", uuid=uuid, updates={"value": True})

    def positions(self, name: str) -> list[tuple[float, float, float]]:
        with self._lock:
            return [
                tuple(m["position"])
                for m in self.messages
                if m.get("type") == "SetPositionMessage" and m.get("name") == name
            ]

    def wait_for(self, predicate, timeout: float = WAIT_S) -> bool:
        return wait_until(predicate, timeout)

    LAST_ELEMENT = "Download replay (HTML)"  # the panel is built top down: this one comes last

    def gui_uuid(self, label: str) -> str:
        """The uuid of this viewer's GUI element with this label (its panel is its own), once the
        whole panel is built and wired."""
        assert self.wait_for(lambda: self._gui_uuid(self.LAST_ELEMENT) is not None), "the panel never arrived"
        assert self.wait_for(lambda: self._gui_uuid(label) is not None), f"no GUI element labelled {label!r}"
        return self._gui_uuid(label)

    def _gui_uuid(self, label: str) -> str | None:
        with self._lock:
            for m in self.messages:
                if m.get("type", "").startswith("Gui") and m.get("props", {}).get("label") == label:
                    return m["uuid"]
        return None

    def props(self, label: str) -> dict:
        """The latest props of this viewer's GUI element `label` (creation, then its updates)."""
        uuid = self.gui_uuid(label)
        props: dict = {}
        with self._lock:
            for m in self.messages:
                if m.get("uuid") == uuid:
                    props.update(m.get("props", {}))
                    props.update(m.get("updates", {}))
        return props

    def download_parts(self) -> tuple[dict | None, list[dict]]:
        """The first file download's start message (None before it) and the parts received so far."""
        with self._lock:
            start = next((m for m in self.messages if m.get("type") == "FileTransferStartDownload"), None)
            got = [m for m in self.messages if m.get("type") == "FileTransferPart"]
        return start, got

    def wait_for_download(self, timeout: float) -> tuple[dict | None, list[dict]]:
        """download_parts() once every part of the first download has arrived (or timeout passed):
        each look scans every message received, so a few times a second, not a hundred."""

        def complete() -> bool:
            start, got = self.download_parts()
            return start is not None and len(got) >= start["part_count"]

        wait_until(complete, timeout=timeout, poll=0.25)
        return self.download_parts()

    def notifications(self) -> list[str]:
        with self._lock:
            return [
                m.get("props", {}).get("body", "") for m in self.messages if m.get("type") == "NotificationShowMessage"
            ]

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        with contextlib.suppress(ConnectionClosed, OSError):  # closed already, by either side
            self.ws.close()


def flood(port: int, rate: float, seconds: float, out=None) -> None:
    """A hostile viewer (run it in its own process): gizmo updates at `rate` per second for
    `seconds`, as fast as its connection takes them; puts (sent, closed by the server) on `out`."""
    client = ViserTestClient(port)
    name, owner = "/target", client.owner("/target")
    payload = msgspec.msgpack.encode(
        {
            "type": "TransformControlsUpdateMessage",
            "name": name,
            "owner": owner,
            "wxyz": [1.0, 0.0, 0.0, 0.0],
            "position": [0.01, 0.02, 0.09],
        }
    )
    sent, start = 0, time.perf_counter()
    try:
        while time.perf_counter() - start < seconds and not client.closed:
            client.ws.send(payload)
            sent += 1
            ahead = sent / rate - (time.perf_counter() - start)
            if ahead > 0:
                time.sleep(ahead)
    except (ConnectionClosed, OSError):  # the server closed the connection: what a flood is for
        pass
    closed = wait_until(lambda: client.closed)  # the server's close (at once, or late on a loaded machine)
    client.close()
    if out is not None:
        out.put((sent, closed))


def download(port: int, label: str, clicks: int, out) -> None:
    """A viewer (run it in its own process) that clicks the download button `label` `clicks`
    times and waits for the file; puts (bytes received, announced size, newlines, notices)."""
    client = ViserTestClient(port)
    button = client.gui_uuid(label)
    for _ in range(clicks):
        client.click(button)

    start, got = client.wait_for_download(timeout=300)
    body = b"".join(bytes(m["content"]) for m in sorted(got, key=lambda m: m["part_index"]))
    out.put((len(body), start["size_bytes"] if start else -1, body.count(b"\n"), client.notifications()))
    client.close()


def churn(port: int, connections: int, out) -> None:
    """Connection churn (run it in its own process): open and close `connections` viewers as fast
    as the server takes them; puts (opened, refused at the handshake or the socket, seconds) on `out`."""
    from websockets.exceptions import InvalidStatus

    opened = refused = 0
    start = time.perf_counter()
    for _ in range(connections):
        try:
            client = ViserTestClient(port)
        except (InvalidStatus, ConnectionRefusedError):  # 503 at the handshake; or the socket, whose
            refused += 1  # backlog a loaded machine's server had not drained (seen under 2 busy processes)
            continue
        opened += 1
        client.close()
    out.put((opened, refused, time.perf_counter() - start))
