"""The Presenter folder (off loopback only): a spectator enters the key to steer."""

from __future__ import annotations

import viser

from blindgrasp.app.access import KEY_GAP_S, KEY_TRIES
from blindgrasp.app.panel import Folder

REFUSALS = {
    "wrong": "that is not the presenter key",
    "wait": f"one try every {KEY_GAP_S:g} s: wait a moment",
    "busy": "too many tries on this server: wait a moment",
}


class PresenterFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        with gui.add_folder("Presenter"):
            self.note = gui.add_markdown("You are watching. Whoever has the presenter key (printed where the server "
                                         "started) steers.")  # fmt: skip
            self.key = gui.add_text("Presenter key", "")
            self.become = gui.add_button("Become presenter", icon=viser.Icon.KEY)

        @self.become.on_click
        async def _(event) -> None:
            if event.client is None or event.client.client_id != panel.client.client_id:
                return
            key, self.key.value = self.key.value, ""
            verdict = panel.app.access.promote(event.client.client_id, key)
            if verdict == "ok":
                self.note.content = "You are the presenter: you steer."
                self.key.visible = self.become.visible = False
                panel.set_steering(True)
            elif verdict == "out":
                panel.refuse(f"that is not the presenter key ({KEY_TRIES} wrong keys: disconnected)")
                panel.app.disconnect(panel.client, "too many wrong presenter keys", delay=0.5)
            else:
                panel.refuse(REFUSALS[verdict])
