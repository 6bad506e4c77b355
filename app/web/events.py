"""viser's event loop: the one thread every viser call of the app runs on.

viser reads each viewer's socket, runs `async def` callbacks and sends every message from one
asyncio loop. Its message buffer is not safe from other threads: a write from the drawing thread
set an asyncio.Event there while the loop iterated its waiters ("deque mutated during iteration",
under 8 viewers and load), and a write landing between viser's "store a viewer's edit" and "run its
callback" lost a drag. So the drawing thread computes, and hands its writes to this loop; exports
send their notifications and file parts through it; the panel's callbacks already run on it.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import threading
from collections.abc import Callable

import viser


class ServerStopped(RuntimeError):
    """viser's event loop is closed: the server is stopping."""


class EventLoop:
    """Run functions on one viser server's event loop."""

    def __init__(self, server: viser.ViserServer) -> None:
        self._loop: asyncio.AbstractEventLoop = server.get_event_loop()
        self.thread_id = -1  # not known until the loop has answered
        self.thread_id = self.run(threading.get_ident)

    def here(self) -> bool:
        """The calling thread is the event loop's."""
        return threading.get_ident() == self.thread_id

    def call(self, fun: Callable, *args) -> None:
        """fun(*args) on the event loop, soon, in the order of calls (returns at once; nothing
        happens once the server has stopped). An exception is logged by asyncio."""
        try:
            self._loop.call_soon_threadsafe(fun, *args)
        except RuntimeError:  # the loop is closed: the server is stopping
            pass

    def run(self, fun: Callable, *args, timeout: float | None = 60.0):
        """fun(*args) on the event loop, and its result (or its exception) here. On the loop itself
        it is called at once. ServerStopped when the loop is closed; TimeoutError when it is too
        busy to get to it in `timeout` s (fun still runs then, in its turn)."""
        if self.here():
            return fun(*args)
        future: concurrent.futures.Future = concurrent.futures.Future()

        def call() -> None:
            if not future.set_running_or_notify_cancel():
                return
            try:
                future.set_result(fun(*args))
            except BaseException as exc:  # handed to the caller, who raises it
                future.set_exception(exc)

        try:
            self._loop.call_soon_threadsafe(call)
        except RuntimeError:
            raise ServerStopped("the web server is stopping") from None
        return future.result(timeout)

    def barrier(self, timeout: float = 60.0) -> None:
        """Return once everything handed to the loop before this call has run."""
        self.run(lambda: None, timeout=timeout)
