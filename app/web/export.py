"""Downloads that stream: one export per viewer at a time, MAX_DOWNLOADS on the server, one build
at a time, built once into a temporary file, handed to viser a chunk at a time as that viewer's
connection takes them.

Building the whole file in memory per click (and viser's own send_file_download, which queues
every part at once) is what let repeated clicks grow the server by hundreds of MB and stall
the other viewers. Here memory stays at about one chunk per download in flight, a viewer that
stops reading only stalls its own download, and the file is deleted when it is done.
"""

from __future__ import annotations

import contextlib
import mimetypes
import multiprocessing
import os
import secrets
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import viser

from blindgrasp.app.web import viser_private
from blindgrasp.sim.backends.snapshot import SNAPSHOT_COLUMNS
from blindgrasp.sim.explain import roll_since, tips_in_object
from blindgrasp.sim.output.files import csv_columns, write_csv
from blindgrasp.sim.output.video import ESTIMATE_COLUMNS, SPEED_RANGE
from blindgrasp.sim.output.video import VIDEO_COLUMNS as DRAWN_COLUMNS
from blindgrasp.sim.run import TRAJECTORY, trajectory_names  # noqa: F401 (TRAJECTORY: the tests')
from blindgrasp.sim.study.pool import die_with_parent
from blindgrasp.sim.views import FIRST_VIEW

VIDEO_COLUMNS = DRAWN_COLUMNS + ESTIMATE_COLUMNS  # the server's video export: what the video draws, the estimate too
CHUNK_BYTES = 256 * 1024
IN_FLIGHT = 2  # chunks queued for a viewer and not yet sent
CSV_ROWS_PER_WRITE = 2000
# A build's time limit grows with the rows it formats (an HTML replay of a full 3-minute history is
# the slowest: measured in the note of issue 35); the base covers a child's start and imports.
BUILD_TIMEOUT_BASE_S = 120.0
BUILD_TIMEOUT_PER_ROW_S = 0.02
BUILD_NICE = 5  # the build child's niceness increment: the simulation comes first, the build is not starved
MAX_DOWNLOADS = 3  # under way at once, server-wide (one builds, the others wait their turn or stream)
VIDEO_S = 20.0  # the app's video: at most this many seconds of video, the newest of the recorded window
VIDEO_TIMEOUT_S = 1200.0  # 600 frames at up to 2 s each on a loaded CPU (0.05 to 0.3 s is usual)
FOLDER_PREFIX = "blindgrasp-export-"  # + the server's pid + "-": a folder whose server is gone is swept


def build_timeout(rows: int) -> float:
    """How long a build of `rows` recorded rows may take [s]."""
    return BUILD_TIMEOUT_BASE_S + BUILD_TIMEOUT_PER_ROW_S * rows


def video_meta(shown, view: str | None) -> dict:
    """What the app's video is made with: the model, the viewer's camera preset and the page's speed
    (within the video's SPEED_RANGE), as the published view `shown` has them."""
    speed = min(max(float(shown.speed), SPEED_RANGE[0]), SPEED_RANGE[1])
    return {
        "mjcf": shown.mjcf,
        "view": view or FIRST_VIEW,
        "speed": speed,
        "video_s": VIDEO_S,
        "timeout_s": VIDEO_TIMEOUT_S,
    }


def video_window(t: np.ndarray, speed: float, seconds: float = VIDEO_S) -> tuple[float, float]:
    """The newest `seconds` of video of the recorded times t: [t_end - seconds * speed, t_end]."""
    first, last = float(t[0]), float(t[-1])
    return max(first, last - seconds * speed), last


def export_names(models, primary: str) -> list[str]:
    """The arrays an export holds: exactly those `blindgrasp run` writes (sim.run.trajectory_names)
    of the primary model, then those of a second model (its columns "paper:q" ...)."""
    own = trajectory_names(set(SNAPSHOT_COLUMNS) | set(DERIVED))
    names = list(own)
    for model in models:
        if model != primary:
            names += [f"{model}:{k}" for k in own if k != "t"]
    return names


# Arrays of the run's files that the page's recording does not keep but computes from what it
# keeps: name -> the columns it is computed from (in export_arrays).
DERIVED = {"roll": ("x0", "x", "R")}


def export_arrays(recording, names, references=None) -> dict[str, np.ndarray]:
    """Those arrays as the file's: the contract's names, then paper_q, paper_x, ... `roll` (each
    contact's move over its face since the grasp) is computed from the tip centres, against each
    model's sample at t = 0 in `references` (column prefix -> Snapshot: "" the primary's, "paper:"
    a second model's; without one, against the first row kept)."""
    wanted = [k for k in names if k.rsplit(":", 1)[-1] not in DERIVED]
    needed = list(wanted)
    for k in names:
        base = k.rsplit(":", 1)[-1]
        if base in DERIVED:
            prefix = k[: len(k) - len(base)]
            needed += [prefix + c for c in DERIVED[base] if prefix + c not in needed]
    data = recording.data(names=needed)
    out = {}
    for k in names:
        base = k.rsplit(":", 1)[-1]
        if base == "roll":
            prefix = k[: len(k) - len(base)]
            c = tips_in_object(data[prefix + "x0"], data[prefix + "x"], data[prefix + "R"])
            ref = (references or {}).get(prefix)
            grasp = tips_in_object(ref.x0, ref.x, ref.R) if ref is not None else c[0]
            value = roll_since(c, grasp).astype(np.float32) if len(c) else np.zeros((0, 3, 2), np.float32)
        else:
            value = data[k]
        out[k.replace(":", "_")] = value
    return out


def write_npz(path: Path, data: dict[str, np.ndarray]) -> None:
    with open(path, "wb") as f:
        np.savez(f, **data)


def write_csv_file(path: Path, data: dict[str, np.ndarray], names) -> None:
    """The CSV a block of rows at a time (the text of 3 minutes would be 60 MB at once)."""
    n = len(data["t"])
    with open(path, "w") as f:
        for start in range(0, max(n, 1), CSV_ROWS_PER_WRITE):
            block = {k: v[start : start + CSV_ROWS_PER_WRITE] for k, v in data.items()}
            if start == 0:
                write_csv(f, block, names)
            else:
                np.savetxt(f, csv_columns(block, names)[1], delimiter=",", fmt="%.9g")


def build(kind: str, data_path: str, out_path: str, meta: dict) -> None:
    """Make the file to send from the recorded columns in data_path (an .npz): a child
    process's work, so that formatting 18,000 CSV rows or 9,000 replay frames never takes the
    server's interpreter away from the simulation and the viewers. The child dies with the
    server (SIGTERM, which removes its folder), and runs at BUILD_NICE."""
    folder = Path(data_path).parent

    def ended(signum, frame) -> None:
        shutil.rmtree(folder, ignore_errors=True)
        os._exit(1)

    signal.signal(signal.SIGTERM, ended)
    die_with_parent(signal.SIGTERM)
    if os.getppid() != meta.get("parent", os.getppid()):  # the server died before the line above
        ended(signal.SIGTERM, None)
    with contextlib.suppress(OSError):
        os.nice(meta.get("nice", BUILD_NICE))  # the simulation comes first
    with np.load(data_path) as npz:
        data = {k: npz[k] for k in npz.files}
    if kind == "csv":
        write_csv_file(Path(out_path), data, list(data))
    elif kind == "html":
        from blindgrasp.app.web.replay import frames_every, replay_html
        from blindgrasp.control.kinematics import HandKinematics
        from blindgrasp.sim.recording import snapshot_from_row

        models, sample_dt = meta["models"], meta["sample_dt"]
        frames = [
            {
                m: snapshot_from_row({k: v[i] for k, v in data.items()}, "" if m == models[0] else f"{m}_")
                for m in models
            }
            for i in frames_every(range(len(data["t"])), sample_dt)
        ]
        html = replay_html(frames, HandKinematics(meta["mjcf"]), (np.array(meta["x_m0"]), np.array(meta["r_virtual0"])))
        Path(out_path).write_text(html)
    elif kind == "rrd":
        from blindgrasp.sim.output.rerun import write_rrd

        write_rrd(Path(out_path), data, meta["models"], meta["mjcf"], "blindgrasp app")
    else:
        raise ValueError(f"unknown export {kind!r}")


class ExportCancelled(Exception):
    """The viewer left, or the server is stopping."""


class Exporter:
    """Exports, limited server-wide: at most MAX_DOWNLOADS under way at once (building, waiting
    to build, or streaming; a click beyond is told to try again), one per viewer. CSV, npz, HTML
    and .rrd are built one at a time (the frozen recording copied to a temporary .npz, which is
    the npz download as it stands, then a child process builds the file from it); a video renders
    in its own child, one at a time, apart from them (it takes minutes: another viewer's CSV does
    not wait for it). Each file is streamed to its viewer and deleted. A viewer that leaves
    cancels its export (its child is killed); shutdown() ends every child and removes every
    temporary folder. What reaches viser (notifications, file parts) goes through its event loop.

    Shared by the export threads and viser's event loop: `_busy`, `_children`, `_folders` and the
    counts, under `_lock`."""

    def __init__(self, events, nice: int = BUILD_NICE) -> None:
        self.events = events
        self.nice = nice  # the build and render children's niceness increment, in [0, 19]
        self._busy: set[int] = set()
        self._lock = threading.Lock()
        self._build = threading.Lock()  # one CSV / npz / HTML / .rrd build at a time, server-wide
        self._video = threading.Lock()  # one video render at a time, server-wide
        self._children: set = set()
        self._folders: set[Path] = set()
        self._stopping = threading.Event()
        self._completed = 0
        self._cancelled = 0
        self._failed: list[str] = []
        sweep_folders()

    @property
    def completed(self) -> int:
        with self._lock:
            return self._completed

    @property
    def cancelled(self) -> int:
        with self._lock:
            return self._cancelled

    @property
    def failed(self) -> list[str]:
        with self._lock:
            return list(self._failed)

    def busy(self, client_id: int) -> bool:
        with self._lock:
            return client_id in self._busy

    def busy_any(self) -> bool:
        """Some export is under way (building, waiting, or streaming)."""
        with self._lock:
            return bool(self._busy)

    def start(
        self,
        client: viser.ClientHandle,
        filename: str,
        kind: str,
        arrays: Callable[[], dict],
        meta: dict | None = None,
        done: Callable[[str | None], None] | None = None,
        rows: int = 0,
    ) -> str | None:
        """Export `arrays()` (of `rows` recorded rows) as `kind` to `client`; the refusal (and
        nothing started) when this viewer already has an export under way or the server has
        MAX_DOWNLOADS. done(error or None) is called on the event loop when it has ended."""
        with self._lock:
            if self._stopping.is_set():
                return "the server is stopping"
            if client.client_id in self._busy:
                return "your previous download is still being sent: one at a time"
            if len(self._busy) >= MAX_DOWNLOADS:
                return f"the server is busy with {MAX_DOWNLOADS} other downloads: try again in a moment"
            self._busy.add(client.client_id)
        thread = threading.Thread(
            target=self._work,
            args=(client, filename, kind, arrays, {"rows": rows, **(meta or {})}, done),
            daemon=True,
            name=f"blindgrasp-export-{client.client_id}",
        )
        thread.start()
        return None

    def _check(self, client) -> None:
        if self._stopping.is_set():
            raise ExportCancelled("the server is stopping")
        if viser_private.client_gone(client):
            raise ExportCancelled("the viewer left")

    def _work(self, client, filename: str, kind: str, arrays, meta: dict, done) -> None:
        error = None
        folder = Path(tempfile.mkdtemp(prefix=f"{FOLDER_PREFIX}{os.getpid()}-"))
        with self._lock:
            self._folders.add(folder)
        try:
            turn = self._video if kind == "mp4" else self._build
            while not turn.acquire(timeout=0.1):  # waiting its turn; cancelled if the viewer leaves
                self._check(client)
            try:
                self._check(client)
                out = folder / Path(filename).name
                if kind == "mp4":  # its own light renderer child, not a build child
                    self._render_video(client, arrays(), out, meta)
                else:
                    data_path = folder / "data.npz"
                    write_npz(data_path, arrays())  # the copy lives only while it is written
                    out = data_path if kind == "npz" else self._run_child(client, kind, data_path, out, meta)
            finally:
                turn.release()
            stream_file(client, out, filename, self.events, stop=self._stopping)
            with self._lock:
                self._completed += 1
        except ExportCancelled:
            with self._lock:
                self._cancelled += 1
        except Exception as exc:  # a failed export is reported to its viewer, never raised into viser
            error = f"{filename}: {exc}"
            with self._lock:
                self._failed.append(error)
        finally:
            shutil.rmtree(folder, ignore_errors=True)
            with self._lock:
                self._folders.discard(folder)
                self._busy.discard(client.client_id)
            if done is not None and not self._stopping.is_set():
                self.events.call(done, error)

    def _render_video(self, client, data: dict, out: Path, meta: dict) -> None:
        """The video by its own light renderer child (sim/output/video.py), niced, checked between
        frames: a viewer who leaves, the server stopping or the time running out ends it (and it)."""
        from blindgrasp.sim.output.video import render_video

        deadline = time.monotonic() + meta["timeout_s"]

        def going(fraction: float) -> None:
            self._check(client)
            if time.monotonic() > deadline:
                raise TimeoutError(f"rendering it took more than {meta['timeout_s']:.0f} s")

        render_video(
            data,
            out,
            view=meta["view"],
            speed=meta["speed"],
            mjcf=meta["mjcf"],
            nice=self.nice,
            window=video_window(data["t"], meta["speed"], meta["video_s"]),
            progress=going,
        )

    def _run_child(self, client, kind: str, data_path: Path, out: Path, meta: dict) -> Path:
        meta = {**meta, "parent": os.getpid(), "nice": self.nice}
        child = multiprocessing.get_context("spawn").Process(
            target=build, args=(kind, str(data_path), str(out), meta), daemon=True
        )
        with self._lock:
            self._children.add(child)
        timeout = build_timeout(meta.get("rows", 0))
        try:
            child.start()
            deadline = time.monotonic() + timeout
            while child.is_alive():
                child.join(0.1)
                try:
                    self._check(client)
                except ExportCancelled:
                    child.kill()
                    child.join(5.0)
                    raise
                if time.monotonic() > deadline:
                    child.kill()
                    child.join(5.0)
                    raise TimeoutError(f"building it took more than {timeout:.0f} s")
            if child.exitcode != 0 or not out.exists():
                raise RuntimeError(f"building it failed (exit status {child.exitcode})")
            return out
        finally:
            with self._lock:
                self._children.discard(child)

    def shutdown(self) -> None:
        """End every build child and remove every temporary folder (serve's Ctrl+C and SIGTERM)."""
        self._stopping.set()
        with self._lock:
            children, folders = list(self._children), list(self._folders)
        for child in children:
            with contextlib.suppress(OSError, ValueError, AssertionError):  # gone already, or never started
                child.kill()
                child.join(5.0)
        for folder in folders:
            shutil.rmtree(folder, ignore_errors=True)


def sweep_folders(root: Path | None = None) -> list[Path]:
    """Remove the export folders of servers that are gone (killed: no shutdown() ran); the removed."""
    root = Path(tempfile.gettempdir()) if root is None else root
    removed = []
    for folder in root.glob(f"{FOLDER_PREFIX}*-*"):
        pid = folder.name[len(FOLDER_PREFIX) :].split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's
        return True
    return True


def stream_file(
    client: viser.ClientHandle,
    path: Path,
    filename: str,
    events,
    chunk: int = CHUNK_BYTES,
    stop: threading.Event | None = None,
) -> None:
    """Send a file to one viewer as viser's download messages (queued on its event loop), never
    more than IN_FLIGHT chunks ahead of what its connection has sent."""
    size = path.stat().st_size
    parts = max(1, -(-size // chunk))
    uuid = secrets.token_hex(16)
    mime = mimetypes.guess_type(filename, strict=False)[0] or "application/octet-stream"
    events.run(
        viser_private.queue_message,
        client,
        viser_private.FileTransferStartDownload(
            save_immediately=True,
            transfer_uuid=uuid,
            filename=filename,
            mime_type=mime,
            part_count=parts,
            size_bytes=size,
        ),
    )
    with open(path, "rb") as f:
        for index in range(parts):
            while viser_private.pending_parts(client, uuid) >= IN_FLIGHT:
                if viser_private.client_gone(client):
                    raise ExportCancelled("the viewer left during the download")
                if stop is not None and stop.is_set():
                    raise ExportCancelled("the server is stopping")
                time.sleep(0.005)
            part = viser_private.FileTransferPart(None, transfer_uuid=uuid, part_index=index, content=f.read(chunk))
            events.run(_send, client, part)


def _send(client: viser.ClientHandle, message) -> None:
    viser_private.queue_message(client, message)
    client.flush()
