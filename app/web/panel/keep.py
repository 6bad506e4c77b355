"""The Steer tab's "Keep" folder: "Save my steering as a scenario" (a scenario TOML of every
set-point, push and switch since the last reset, with their simulated times) and "Save session"
(one data-only file: the history, the scenario, the settings, the branches), both as downloads.

Both are read on the simulation thread (loop.inspect) from a worker thread, so viser's event
loop never waits for the simulation; the file goes to this viewer alone. Any viewer may keep a
copy: it changes nothing.
"""

from __future__ import annotations

import asyncio

import viser

from blindgrasp.app.web.panel import Folder
from blindgrasp.control.errors import BlindgraspError

STEERING_FILE = "my_steering.toml"
SESSION_FILE = "blindgrasp_session.bgsession"
STEERING_LABEL, SESSION_LABEL = "Save my steering as a scenario", "Save session"


class KeepFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        with gui.add_folder("Keep", expand_by_default=False):
            self.steering = gui.add_button(
                STEERING_LABEL,
                icon=viser.Icon.DOWNLOAD,
                hint="every set-point (gizmo, keys, boxes), push and switch since the last Reset, with its "
                "simulated time: `blindgrasp run --scenario my_steering.toml` plays it again",
            )
            self.session = gui.add_button(
                SESSION_LABEL,
                icon=viser.Icon.DEVICE_FLOPPY,
                hint="the history, the scenario, the settings and the branches in one file: "
                "`blindgrasp serve --open FILE` opens it again",
            )
        self.steering.on_click(self._clicked(self._steering))
        self.session.on_click(self._clicked(self._session))

    def _clicked(self, make):
        async def callback(event) -> None:
            panel = self.panel
            if event.client is None or event.client.client_id != panel.client.client_id:
                return
            try:
                name, data, note = await asyncio.to_thread(make)
            except BlindgraspError as exc:
                panel.refuse(f"nothing saved: {exc}")
                return
            if panel.gone:
                return
            panel.client.send_file_download(name, data)
            if note:
                panel.notify(note)

        return callback

    def _steering(self) -> tuple[str, bytes, str | None]:
        from blindgrasp.app.loop.session import steering_toml

        text, inexact = self.panel.app.loop.inspect(steering_toml)
        note = f"{STEERING_FILE}: not kept: {', '.join(inexact)}" if inexact else None
        return STEERING_FILE, text.encode("utf-8"), note

    def _session(self) -> tuple[str, bytes, str | None]:
        from blindgrasp.app.loop.session import pack_session, session_parts

        parts = self.panel.app.loop.inspect(session_parts)  # the copies on the simulation thread ...
        return SESSION_FILE, pack_session(parts), None  # ... compressed here
