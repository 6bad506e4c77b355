"""What a panel needs of the app that hosts it: a small Protocol, so that the panels depend on
these few names and not on the server (app/web/server.py's App satisfies it)."""

from __future__ import annotations

from typing import Protocol

import viser

from blindgrasp.app.lesson.player import LessonPlayer
from blindgrasp.app.loop.simloop import SimLoop
from blindgrasp.app.web.access import Access


class Host(Protocol):
    loop: SimLoop  # submit() commands, read the published view
    server: viser.ViserServer  # its event loop: where the panels write their controls' values
    access: Access  # who steers
    display: dict[str, bool]  # the shared scene's switches (forces, traces, trails)
    study: str | None  # the results.csv the Study folder offers
    lesson: LessonPlayer  # the lesson and chapter in force (the app's, not a viewer's)
    panels: dict  # client id -> that viewer's Panel (the Presenter folder hands over the controls)

    def start_export(self, client: viser.ClientHandle, kind: str, filename: str) -> str | None:
        """Start streaming an export to one viewer; the reason when it is refused."""
        ...
