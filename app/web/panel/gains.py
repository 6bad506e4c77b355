"""The Gains folder: every Table I gain and f_d, each validated against its stated range."""

from __future__ import annotations

import numpy as np

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.web.panel import Folder, Shared
from blindgrasp.control import Gains
from blindgrasp.control.errors import ConfigError
from blindgrasp.control.gains import GAIN_BOUNDS, GAIN_SIZES
from blindgrasp.control.gains import GAIN_UNITS as UNITS


def parse_list(text: str, n: int, name: str) -> np.ndarray:
    """n comma-separated numbers (ConfigError naming the gain otherwise)."""
    try:
        values = [float(v) for v in str(text).replace(";", ",").split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"gain {name}: expected {n} numbers separated by commas, got {text!r}") from None
    if len(values) != n:
        raise ConfigError(f"gain {name}: expected {n} numbers, got {len(values)}")
    return np.array(values)


def _range(name: str) -> str:
    lo, hi = GAIN_BOUNDS[name]
    return f"each in [{lo:g}, {hi:g}] {UNITS[name]}"


class GainsFolder(Folder):
    def __init__(self, panel) -> None:
        super().__init__(panel)
        gui = self.gui
        g = panel.view.settings.gains
        with gui.add_folder("Gains (Table I)"):
            lo, hi = GAIN_BOUNDS["f_d"]
            self.fields = {
                "f_d": self.steerable(gui.add_number("f_d [N]", g.f_d, min=lo, max=hi, step=0.05, hint=_range("f_d")))
            }
            for name in ("K_px", "K_vx", "K_X", "K_Y"):
                self.fields[name] = self.steerable(
                    gui.add_vector3(f"{name} (diag)", tuple(getattr(g, name)), step=0.1, hint=_range(name))
                )
            for name in ("C_i", "C_m", "C_t"):
                self.fields[name] = self.steerable(
                    gui.add_text(
                        f"{name} [N m s/rad]",
                        _as_text(getattr(g, name)),
                        hint=f"{GAIN_SIZES[name]} numbers, {_range(name)}",
                    )
                )
            self.table1 = self.steerable(gui.add_button("Reset gains to Table I"))
        self._shown: Gains = g  # the boxes were made showing it: update() writes only what changes after
        for name, handle in self.fields.items():
            self.on_change(handle)(self._edited(name))

        self.on_click(self.table1, lambda: cmd.SetGains(Gains()))

    def _edited(self, name: str):
        async def callback(event) -> None:
            handle = self.fields[name]
            try:
                if name == "f_d":
                    value = float(handle.value)
                elif name in ("C_i", "C_m", "C_t"):
                    value = parse_list(handle.value, GAIN_SIZES[name], name)
                else:
                    value = np.asarray(handle.value, dtype=float)
                command = cmd.SetGain(name, value)  # validates it alone
            except (ConfigError, ValueError, TypeError) as exc:
                self._revert(name)
                if self.panel.allowed(event):
                    self.panel.refuse(str(exc))
                return
            if not self.panel.submit(event, command):
                self._revert(name)

        return callback

    def _revert(self, name: str) -> None:
        self._show(name, self.panel.view.settings.gains)

    def _show(self, name: str, gains: Gains) -> None:
        value = getattr(gains, name)
        handle = self.fields[name]
        if name == "f_d":
            self.panel.show(handle, float(value))
        elif name in ("C_i", "C_m", "C_t"):
            self.panel.show(handle, _as_text(value))
        else:
            self.panel.show(handle, tuple(float(v) for v in value))

    def update(self, view: LoopView, shared: Shared) -> None:
        gains = view.settings.gains
        if gains is self._shown:
            return
        previous, self._shown = self._shown, gains
        for name in GAIN_SIZES:
            if not np.array_equal(getattr(previous, name), getattr(gains, name)):
                self._show(name, gains)


def _as_text(values) -> str:
    return ", ".join(f"{v:g}" for v in values)
