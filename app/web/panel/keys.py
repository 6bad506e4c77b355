"""Keys that steer: the command palette's commands (Ctrl/Cmd+K) with their hotkeys, the same nudges
as buttons in the Target folder (for touch), the step sizes, and the "Keys" help of the Steer tab.

The labels are a contract (docs/teleoperation.md, the tests): "Target +x" ... "Target -z" move
x_d one step along a world axis, "Turn +x" ... "Turn -z" turn R~_d one step about one, and "Play /
pause", "Target = grasp frame", "Faster", "Slower". Each nudge is a `Nudge` command, applied by
the loop to the target in force (quick presses add up, none is lost) and clamped there as the
gizmo's poses are; a spectator's keys send nothing (its commands are disabled, and the loop's
access check refuses any that come).

The key map keeps clear of viser's own keyboard camera (WASD, Q/E and the arrow keys move the
camera, whatever modifier is held: client/src/CameraControls.tsx): the target moves on the
I/J/K/L cluster with U/O for up and down, Shift with the same keys turns it. A key held down
repeats at the browser's (the system's) key-repeat rate, one nudge per repeat: viser's hotkeys
take every keydown, `repeat` or not (measured: docs/teleoperation.md). A panel sends at most
MAX_NUDGES_S nudges of one key a second (the repeats between are dropped), so a held key moves
the target at a rate known in advance whatever the system's repeat is set to.
"""

from __future__ import annotations

import time

import numpy as np

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.panel import Folder
from blindgrasp.control import Targets
from blindgrasp.control.gains import clamp_targets
from blindgrasp.control.rotations import rotation_from_vector_deg

STEPS_MM = ("0.5", "1", "2")  # the key step along an axis [mm]
TURNS_DEG = ("1", "2", "5")  # the key step about an axis [deg]
DEFAULT_STEP_MM, DEFAULT_TURN_DEG = "1", "1"
MAX_NUDGES_S = 20.0  # one viewer's nudges a second at most: a held key moves at most 20 steps/s
SPEEDS = (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0)  # "Faster" and "Slower" step along these (x real time)

AXES = {"x": 0, "y": 1, "z": 2}
# (label, hotkey, modifier): the key map. Shift turns; the camera keeps WASD / Q E / the arrows.
MOVE_KEYS = {"+x": "L", "-x": "J", "+y": "I", "-y": "K", "+z": "O", "-z": "U"}
KEYS: tuple[tuple[str, str, str | None], ...] = (
    *((f"Target {d}", k, None) for d, k in MOVE_KEYS.items()),
    *((f"Turn {d}", k, "shift") for d, k in MOVE_KEYS.items()),
    ("Play / pause", "P", None),
    ("Target = grasp frame", "H", None),
    ("Faster", "F", None),
    ("Slower", "F", "shift"),
)
DIRECTIONS = tuple(MOVE_KEYS)  # "+x", "-x", ...: the buttons' options


def key_name(hotkey: str, modifier: str | None) -> str:
    """A key as the help shows it: "L", "Shift+L"."""
    return f"{modifier.capitalize()}+{hotkey}" if modifier else hotkey


def keys_markdown() -> str:
    """The "Keys" help: the key map, the step sizes, the camera's keys."""
    rows = "\n".join(f"| {label} | {key_name(hotkey, mod)} |" for label, hotkey, mod in KEYS)
    return (
        "Click the scene first (the keys go to the page, not to a box). Ctrl/Cmd+K opens the command "
        "palette, which lists them too.\n\n| Command | Key |\n|---|---|\n"
        f"{rows}\n\nOne press: one step (Target folder: {' / '.join(STEPS_MM)} mm, "
        f"{' / '.join(TURNS_DEG)} deg). A held key repeats at your system's key-repeat rate, at most "
        f"{MAX_NUDGES_S:g} steps a second. The camera keeps viser's keys: W A S D, Q E and the arrows."
    )


def direction(text: str) -> np.ndarray:
    """ "+x" -> (1, 0, 0), "-z" -> (0, 0, -1)."""
    unit = np.zeros(3)
    unit[AXES[text[1]]] = 1.0 if text[0] == "+" else -1.0
    return unit


def next_speed(speed: float, faster: bool) -> float:
    """The next speed of the ladder above (or below) `speed`."""
    if faster:
        return next((s for s in SPEEDS if s > speed + 1e-9), SPEEDS[-1])
    return next((s for s in reversed(SPEEDS) if s < speed - 1e-9), SPEEDS[0])


class Nudges:
    """The palette's commands of one viewer and the Target folder's nudge buttons and step sizes
    (built inside the Target folder: `folder` is the TargetFolder)."""

    def __init__(self, folder: Folder) -> None:
        self.folder, self.panel = folder, folder.panel
        gui = folder.gui
        self.step = folder.steerable(
            gui.add_dropdown("Key step [mm]", STEPS_MM, initial_value=DEFAULT_STEP_MM, hint="one key press or button")
        )
        self.turn_step = folder.steerable(
            gui.add_dropdown(
                "Key turn [deg]", TURNS_DEG, initial_value=DEFAULT_TURN_DEG, hint="one key press or button"
            )
        )
        # (viser's button groups cannot be disabled: a spectator's are hidden, and refused if clicked)
        self.move_buttons = gui.add_button_group(
            "Move x_d", DIRECTIONS, hint="one step along a world axis (keys J L, K I, U O)"
        )
        self.turn_buttons = gui.add_button_group(
            "Turn R~_d", DIRECTIONS, hint="one step about a world axis (Shift + the same keys)"
        )
        self.move_buttons.visible = self.turn_buttons.visible = self.panel.steering
        self._last: dict[tuple[str, bool], float] = {}  # when each nudge of this viewer last went out
        self.clock = time.monotonic  # the clock of that (a test's is moved by hand)

        @self.move_buttons.on_click
        async def _(event) -> None:
            self.nudge(event, str(event.target.value), turn=False)

        @self.turn_buttons.on_click
        async def _(event) -> None:
            self.nudge(event, str(event.target.value), turn=True)

        self.commands = []
        for label, hotkey, modifier in KEYS:
            command = self.panel.client.gui.add_command(
                label,
                description=command_hint(label),
                hotkey=hotkey,
                modifier=modifier,
                disabled=not self.panel.steering,
            )
            command.on_trigger(self._trigger(label))
            self.commands.append(command)

    def _trigger(self, label: str):
        async def triggered(event) -> None:
            kind, _, rest = label.partition(" ")
            if kind in ("Target", "Turn") and rest in MOVE_KEYS:
                self.nudge(event, rest, turn=kind == "Turn")
            elif label == "Play / pause":
                view = self.panel.view
                self.panel.submit(event, cmd.Pause() if view.running or view.mode == "replay" else cmd.Play())
            elif label == "Target = grasp frame":
                self.panel.submit(event, cmd.HomeTarget())
            elif label in ("Faster", "Slower"):
                self.panel.submit(event, cmd.SetSpeed(next_speed(self.panel.view.speed, label == "Faster")))

        return triggered

    def nudge(self, event, which: str, turn: bool) -> None:
        """One step along (or about) a world axis, for this viewer if it steers."""
        if which not in MOVE_KEYS or not self.panel.allowed(event):
            return
        now = self.clock()
        if now - self._last.get((which, turn), -1e9) < 1.0 / MAX_NUDGES_S:  # a held key repeating faster
            return
        self._last[(which, turn)] = now
        unit = direction(which)
        if turn:
            command = cmd.Nudge(turn=tuple(unit * float(self.turn_step.value)), source="keys")
        else:
            command = cmd.Nudge(offset=tuple(unit * float(self.step.value) * 1e-3), source="keys")
        note = clamp_note(self.panel.view, command)
        self.panel.submit(event, command)
        if note:
            self.panel.refuse(note)

    def set_steering(self, on: bool) -> None:
        for command in self.commands:
            command.disabled = not on
        self.move_buttons.visible = self.turn_buttons.visible = on


def command_hint(label: str) -> str:
    """The palette's line under a command's label."""
    if label.startswith("Target ") and label[7:] in MOVE_KEYS:
        return "move x_d one key step along a world axis"
    if label.startswith("Turn "):
        return "turn R~_d one key step about a world axis"
    return {
        "Play / pause": "run or pause the simulation",
        "Target = grasp frame": "x_d, R~_d back to the grasp-time virtual frame",
        "Faster": f"the next speed up ({', '.join(f'{s:g}' for s in SPEEDS)} x real time)",
        "Slower": "the next speed down",
    }[label]


def clamp_note(view: LoopView, command: cmd.Nudge) -> str | None:
    """The clamp's warning for a nudge of the target this viewer last saw (the loop clamps it
    again on the target in force, which a quick press may have moved on)."""
    now = view.settings.targets
    turned = rotation_from_vector_deg(command.turn) @ now.r_d
    return clamp_targets(Targets(now.x_d + np.asarray(command.offset), turned), view.grasp_frame)[1]


class KeysHelp(Folder):
    """The Steer tab's "Keys" folder: the key map (collapsed until opened)."""

    def __init__(self, panel) -> None:
        super().__init__(panel)
        with self.gui.add_folder("Keys", expand_by_default=False):
            self.help = self.gui.add_markdown(keys_markdown())
