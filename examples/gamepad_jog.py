"""Jog the target from a gamepad: the left stick moves x_d in the horizontal plane, the triggers
move it up and down, the right stick turns R~_d (and Shift's role, about z, is the shoulder
buttons), at rates you set; through `app.jog`, the app's one queue, clamp and lecture rule.

    pip install 'blindgrasp[gamepad]'      # pygame, an optional extra (not a core dependency)
    python examples/gamepad_jog.py         # then open the printed address

The device's reading (pygame) cannot be tested without a device; its mapping from axes to a jog,
`jog_of`, is (tests/test_teleop.py, with axis values recorded from an Xbox-layout pad).
"""

from __future__ import annotations

from dataclasses import dataclass

DEADZONE = 0.12  # stick travel read as rest (pads do not centre exactly)
SPEED_M_S = 0.01  # full stick: 10 mm/s
RATE_DEG_S = 20.0  # full stick: 20 deg/s


@dataclass(frozen=True)
class PadLayout:
    """Which of the device's axes and buttons do what (pygame's numbering of an Xbox-layout pad
    under SDL2: axes 0/1 left stick x/y, 3/4 right stick x/y, 2/5 the triggers from -1 (released)
    to 1; buttons 4/5 the shoulders). Stick y is positive downwards."""

    left_x: int = 0
    left_y: int = 1
    right_x: int = 3
    right_y: int = 4
    trigger_down: int = 2
    trigger_up: int = 5
    turn_left: int = 4  # a shoulder button: turn about +z
    turn_right: int = 5


def dead(value: float, zone: float = DEADZONE) -> float:
    """An axis with its dead zone taken out, rescaled to reach 1 at full travel."""
    if abs(value) <= zone:
        return 0.0
    return (abs(value) - zone) / (1.0 - zone) * (1.0 if value > 0 else -1.0)


def trigger(value: float) -> float:
    """A trigger from -1 (released) .. 1 (pressed) as 0 .. 1."""
    return max(0.0, min(1.0, 0.5 * (value + 1.0)))


def jog_of(
    axes,
    buttons=(),
    layout: PadLayout = PadLayout(),
    speed: float = SPEED_M_S,
    rate: float = RATE_DEG_S,
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The jog (v [m/s], w [deg/s], world axes) of one reading of the device: left stick right = +x,
    up = +y; right trigger up = +z, left trigger down; right stick right = a turn about +y, up =
    about +x; the shoulders about +z and -z."""

    def axis(k: int) -> float:
        return float(axes[k]) if k < len(axes) else 0.0

    def pressed(k: int) -> bool:
        return k < len(buttons) and bool(buttons[k])

    up = trigger(axis(layout.trigger_up)) if layout.trigger_up < len(axes) else 0.0
    down = trigger(axis(layout.trigger_down)) if layout.trigger_down < len(axes) else 0.0
    v = (speed * dead(axis(layout.left_x)), -speed * dead(axis(layout.left_y)), speed * (up - down))
    spin = float(pressed(layout.turn_left)) - float(pressed(layout.turn_right))
    w = (-rate * dead(axis(layout.right_y)), rate * dead(axis(layout.right_x)), rate * spin)
    return v, w


def main() -> None:  # pragma: no cover - needs a device
    import time

    import pygame

    import blindgrasp

    pygame.init()
    pygame.joystick.init()
    if pygame.joystick.get_count() == 0:
        raise SystemExit("no gamepad found (pygame sees none)")
    pad = pygame.joystick.Joystick(0)
    app = blindgrasp.start_app("hold")
    print(f"open {app.url}; steering from {pad.get_name()}; Ctrl+C stops")
    last = time.monotonic()
    try:
        while True:
            pygame.event.pump()
            now = time.monotonic()
            axes = [pad.get_axis(k) for k in range(pad.get_numaxes())]
            buttons = [pad.get_button(k) for k in range(pad.get_numbuttons())]
            v, w = jog_of(axes, buttons)
            app.jog(v, w, dt=min(now - last, 0.1))
            last = now
            time.sleep(0.02)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()


if __name__ == "__main__":
    main()
