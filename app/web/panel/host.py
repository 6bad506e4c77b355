"""What a panel needs of the app that hosts it: a small Protocol, so that the panels depend on
these few names and not on the server (app/web/server.py's App satisfies it)."""

from __future__ import annotations

from typing import Protocol

import viser

from blindgrasp.app.lesson.player import LessonPlayer
from blindgrasp.app.loop.simloop import SimLoop
from blindgrasp.app.web.access import Access
from blindgrasp.app.web.events import EventLoop


class Host(Protocol):
    loop: SimLoop  # submit() commands, read the published view
    server: viser.ViserServer
    access: Access  # who steers
    events: EventLoop  # viser's event loop: where every viser write runs
    study: str | None  # the results.csv the Study folder offers
    lesson: LessonPlayer  # the lesson and chapter in force (the app's, not a viewer's)
    panels: dict  # client id -> that viewer's Panel (the Presenter folder hands over the controls)

    def start_export(self, client: viser.ClientHandle, kind: str, filename: str) -> str | None:
        """Start streaming an export to one viewer; the reason when it is refused."""
        ...
