"""The Presenter folder (off loopback only): a viewer's name, the presenter key, and handing over.

Every viewer sets their own short name here. A spectator enters the key to become a presenter;
a presenter sees the viewers by name, live, and can `Let steer` one of them and `Take back` the
controls at once (app/web/access.py decides; the widgets shown or hidden here are only a courtesy).
"""

from __future__ import annotations

import viser

from blindgrasp.app.web.access import KEY_GAP_S, KEY_TRIES
from blindgrasp.app.web.checks import NAME_MAX
from blindgrasp.app.web.markdown import literal
from blindgrasp.app.web.panel import Folder

REFUSALS = {
    "wrong": "that is not the presenter key",
    "wait": f"one try every {KEY_GAP_S:g} s: wait a moment",
    "busy": "too many tries on this server: wait a moment",
}
NO_ONE = "(no spectator)"
ROLE_WORDS = {"presenter": "presenter", "steers": "steers", "watches": "watches"}


def viewer_option(name: str, client_id: int) -> str:
    """A viewer in the presenter's Viewer dropdown: the name, and the id it is picked by."""
    return f"{name} (#{client_id})"


class PresenterFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui, access = self.gui, panel.app.access
        self.me = panel.client.client_id
        with gui.add_folder("Presenter"):
            self.note = gui.add_markdown("")
            self.name = gui.add_text("Your name", access.name(self.me), hint=f"at most {NAME_MAX} characters")
            self.key = gui.add_text("Presenter key", "")
            self.become = gui.add_button("Become presenter", icon=viser.Icon.KEY)
            # The presenter's own: who watches, and handing the controls to one of them.
            self.roster = gui.add_markdown("", visible=False)
            self.pick = gui.add_dropdown("Viewer", (NO_ONE,), visible=False)
            self.let = gui.add_button("Let steer", icon=viser.Icon.STEERING_WHEEL, visible=False)
            self.back = gui.add_button("Take back", icon=viser.Icon.HAND_STOP, visible=False, color="red")
        self._ids: dict[str, int] = {}  # dropdown option (with the id in it) -> client id
        self._roster_seen = -1
        self.show_role()

        @self.name.on_update
        async def _(event) -> None:
            if not self.mine(event) or not self.name.value.strip():  # an emptied box keeps the name
                return
            try:
                access.rename(self.me, self.name.value)
            except ValueError as exc:
                panel.refuse(f"name not changed: {exc}")
                return
            self.show_role()

        @self.become.on_click
        async def _(event) -> None:
            if not self.mine(event):
                return
            key, self.key.value = self.key.value, ""
            verdict = access.promote(self.me, key)
            if verdict == "ok":
                panel.set_steering(True)
                self.show_role()
            elif verdict == "out":
                panel.refuse(f"that is not the presenter key ({KEY_TRIES} wrong keys: disconnected)")
                panel.app.disconnect(panel.client, "too many wrong presenter keys", delay=0.5)
            else:
                panel.refuse(REFUSALS[verdict])

        @self.let.on_click
        async def _(event) -> None:
            student = self._ids.get(self.pick.value)
            if not self.mine(event) or student is None:
                return
            try:
                before = access.let_steer(self.me, student)
            except ValueError as exc:
                panel.refuse(str(exc))
                return
            self.tell(before, False)
            self.tell(student, True)
            self.refresh_roster()

        @self.back.on_click
        async def _(event) -> None:
            if not self.mine(event):
                return
            try:
                before = access.take_back(self.me)
            except ValueError as exc:
                panel.refuse(str(exc))
                return
            self.tell(before, False)
            self.refresh_roster()

    def mine(self, event) -> bool:
        return event.client is not None and event.client.client_id == self.me

    def tell(self, client_id: int | None, steers: bool) -> None:
        """A viewer who got or lost the controls: its panel steers or not at once (its gizmo made
        again at the target in force, mid-drag too), and its page says so."""
        other = self.panel.app.panels.get(client_id) if client_id is not None else None
        if other is None or other.gone:
            return
        other.set_steering(steers)
        for folder in other.folders:
            if isinstance(folder, PresenterFolder):
                folder.show_role()
        other.notify(
            "the presenter let you steer" if steers else "the presenter took the controls back",
            color="green" if steers else "yellow",
        )

    def show_role(self) -> None:
        """The note (who this viewer is and what it may do) and the presenter's own widgets."""
        access = self.panel.app.access
        name = f"**{literal(access.name(self.me))}**"
        presenter = access.is_presenter(self.me)
        if presenter:
            self.note.content = f"You are the presenter ({name}): you steer, and can let a viewer steer."
        elif access.can_steer(self.me):
            self.note.content = (
                f"You steer ({name}): the presenter let you, and can take the controls back at any time."
            )
        else:
            self.note.content = (
                f"You are watching as {name}. Whoever has the presenter key (printed where the "
                "server started) steers, or lets you steer."
            )
        self.key.visible = self.become.visible = not presenter
        for handle in (self.roster, self.pick, self.let, self.back):
            handle.visible = presenter
        if presenter:
            self.refresh_roster()

    def refresh_roster(self) -> None:
        """The viewers by name (markdown, escaped) and the dropdown of those one can let steer."""
        access = self.panel.app.access
        self._roster_seen = access.roster_version
        roster = access.roster()
        lines = [f"**Viewers** ({len(roster)})", ""]
        for client_id, name, role in roster:
            you = " (you)" if client_id == self.me else ""
            lines.append(f"- {literal(name)}{you}: {ROLE_WORDS[role]}")
        self.roster.content = "\n".join(lines)
        # Each option carries its viewer's id, so a pick names one viewer for good: a viewer who takes
        # the name of the one picked (after they changed theirs) is not them; a rename of the one
        # picked keeps them picked.
        chosen = self._ids.get(self.pick.value)
        ids = {viewer_option(name, client_id): client_id for client_id, name, role in roster if role != "presenter"}
        self._ids = ids
        options = tuple(ids) or (NO_ONE,)
        if tuple(self.pick.options) != options:
            self.pick.options = options
        picked = next((option for option, client_id in ids.items() if client_id == chosen), None)
        if picked is not None and self.pick.value != picked:
            self.pick.value = picked

    def update(self, view, shared) -> None:
        if self.pick.visible and self.panel.app.access.roster_version != self._roster_seen:
            self.refresh_roster()
