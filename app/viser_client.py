"""A minimal Python client of viser's websocket protocol, for headless tests and the bench.

Server -> client frames: [8 B msgpack size][8 B zstd size][zstd msgpack][padding][buffers];
client -> server: one msgpack dict per message, with its class name under "type".
"""

from __future__ import annotations

import threading
import time

import msgspec
import viser
import zstandard
from websockets.sync.client import connect


class ViserTestClient:
    def __init__(self, port: int, read: bool = True) -> None:
        """read=False: a stalled viewer that never reads what the server sends."""
        self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                          open_timeout=10, max_queue=1 if not read else 16)  # fmt: skip
        self.messages: list[dict] = []
        self.bytes_received = 0
        self._lock = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._read, daemon=True)
        if read:
            self._thread.start()
        # viser counts a client as connected (GUI callbacks get a client) after its first camera.
        self.send("ViewerCameraMessage", wxyz=[1.0, 0.0, 0.0, 0.0], position=[0.15, 0.15, 0.15], fov=1.0,
                  near=0.01, far=10.0, image_height=480, image_width=640, look_at=[0.0, 0.02, 0.08],
                  up_direction=[0.0, 0.0, 1.0])  # fmt: skip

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
        except Exception:
            pass
        finally:
            self._closed = True

    def send(self, type_name: str, **fields) -> None:
        self.ws.send(msgspec.msgpack.encode({"type": type_name, **fields}))

    def send_raw(self, payload: bytes) -> None:
        self.ws.send(payload)

    def drag_target(self, position, wxyz=(1.0, 0.0, 0.0, 0.0), name: str = "/target", end: bool = True) -> None:
        self.send("TransformControlsDragStartMessage", name=name, owner="")
        self.send(
            "TransformControlsUpdateMessage",
            name=name,
            wxyz=[float(v) for v in wxyz],
            position=[float(v) for v in position],
            owner="",
        )
        if end:
            self.send("TransformControlsDragEndMessage", name=name, owner="")

    def click(self, uuid: str) -> None:
        self.send("GuiUpdateMessage", uuid=uuid, updates={"value": True})

    def positions(self, name: str) -> list[tuple[float, float, float]]:
        with self._lock:
            return [tuple(m["position"]) for m in self.messages if m.get("type") == "SetPositionMessage"
                    and m.get("name") == name]  # fmt: skip

    def wait_for(self, predicate, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.02)
        return False

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        try:
            self.ws.close()
        except Exception:
            pass
