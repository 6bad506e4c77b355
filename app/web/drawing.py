"""One drawing worker: the simulation thread publishes a view and goes on; this thread turns the
newest view into scene and panel updates. A view published while another is being drawn
supersedes any still waiting, so a slow page (many viewers, a big plot) costs frames, never
physics."""

from __future__ import annotations

import threading
from collections.abc import Callable


class Drawer:
    """draw(view) on its own thread, for the newest view offered; on_error(exc) for a draw that raised."""

    def __init__(self, draw: Callable[[object], None], on_error: Callable[[Exception], None]) -> None:
        self._draw, self._on_error = draw, on_error
        self._ready = threading.Condition()
        self._view = None
        self._stopped = False
        self._drawn_seq = -1  # the newest view drawn (its seq)
        self.drawn = 0  # views drawn
        self.superseded = 0  # views replaced by a newer one before they were drawn
        self._thread = threading.Thread(target=self._run, name="blindgrasp-draw", daemon=True)
        self._thread.start()

    def offer(self, view) -> None:
        """The newest view (any thread; returns at once)."""
        with self._ready:
            if self._view is not None:
                self.superseded += 1
            self._view = view
            self._ready.notify_all()

    def _run(self) -> None:
        while True:
            with self._ready:
                while self._view is None and not self._stopped:
                    self._ready.wait()
                if self._stopped:
                    return
                view, self._view = self._view, None
            try:
                self._draw(view)
            except Exception as exc:  # a drawing bug is reported, and the next view is drawn
                self._on_error(exc)
            with self._ready:
                self.drawn += 1
                self._drawn_seq = max(self._drawn_seq, getattr(view, "seq", self._drawn_seq))
                self._ready.notify_all()

    def wait_drawn(self, seq: int, timeout: float = 30.0) -> None:
        """Wait until the view numbered `seq`, or a newer one, has been drawn."""
        with self._ready:
            if not self._ready.wait_for(lambda: self._drawn_seq >= seq or self._stopped, timeout):
                raise TimeoutError(f"view {seq} was not drawn in {timeout:g} s (drawn: {self._drawn_seq})")

    def stop(self, timeout: float = 5.0) -> None:
        with self._ready:
            self._stopped = True
            self._ready.notify_all()
        self._thread.join(timeout)
