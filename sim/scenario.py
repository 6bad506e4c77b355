"""Scenario files (assets/scenarios/*.toml): loading, validation and the set-point timeline.

    name = "paper-steps"
    keyframe = "paper"          # initial posture from assets/hand.xml
    duration = 6.0              # s
    gravity = false
    [gains]                     # optional overrides of Table I: f_d, K_px, K_vx, K_X, K_Y, C_i, C_m, C_t
    [[setpoint]]                # holds from t until the next setpoint; each states its whole target
    t = 0.0
    x_offset = [0.0, 0.0, 0.0]  # m, from x_M(0); or x = [..] for an absolute point (both within 50 mm)
    rotation_axis = [0.0, 0.0, 1.0]   # R~_d = Rot(axis, deg) . R~(0); both optional (identity)
    rotation_deg = 0.0
    [[disturbance]]             # optional: a push the controller cannot see
    t = 1.0                     # s, start
    duration = 0.05             # s
    force = [0.3, 0.0, 0.0]     # N, world frame, at the object's centre of mass
    torque = [0.0, 0.0, 0.0]    # N m, world frame (optional)

    [[change]]                  # optional: settings switched at t (a steering saved by the app)
    t = 2.0                     # s
    gains = { K_px = 2.0 }      # any of [gains]' keys: these change, the others stay
    terms = { u_r = false, steer = "virtual" }   # any of [terms]' keys
    gravity = false             # as the top-level gravity
    speed = 0.5                 # x real time: the app's speed then (a headless run ignores it)

gravity may also be a vector [gx, gy, gz] in m/s^2 (true is [0, 0, -9.81]); an optional
[terms] table switches the terms of (27) (u_s, u_x, u_r: true; u_g, the gravity compensation
of control/gravity.py: false; reflex, the squeeze reflex of control/force_observer.py: false)
for this scenario, and its steer = "object" steers the object
instead of the virtual frame (control/steer.py; "virtual", the paper's, by default). Every field
is checked; an error names the file, the field and what was expected.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from blindgrasp.control.errors import ConfigError
from blindgrasp.control.gains import (
    GAIN_SIZES,
    STEER_MODES,
    TARGET_LIMIT_OFFSET_M,
    TARGET_LIMIT_TURN_DEG,
    TERM_NAMES,
    Gains,
    Targets,
    Terms,
)
from blindgrasp.control.paths import HAND_XML, SCENARIOS, packaged, packaged_names
from blindgrasp.control.rotations import rotation_about
from blindgrasp.sim.backends.push import MAX_FORCE_N, MAX_TORQUE_NM
from blindgrasp.sim.gravity import gravity_of

TOP_KEYS = {"name", "keyframe", "duration", "gravity", "gains", "terms", "setpoint", "disturbance", "change"}
TERM_KEYS = TERM_NAMES
SETPOINT_KEYS = {"t", "x_offset", "x", "rotation_axis", "rotation_deg"}
DISTURBANCE_KEYS = {"t", "duration", "force", "torque"}
CHANGE_KEYS = {"t", "gains", "terms", "gravity", "speed"}
SPEED_RANGE = (0.01, 64.0)  # x real time: the app's speeds (app/loop/commands.py MIN_SPEED, MAX_SPEED)
MAX_DURATION = 3600.0  # s
MAX_GRAVITY = 100.0  # m/s^2


class ScenarioError(ConfigError):
    """A scenario file is missing or wrong; the message names the file and the field."""


@dataclass(frozen=True)
class Setpoint:
    t: float
    x_offset: np.ndarray | None = None  # relative to x_M(0)
    x: np.ndarray | None = None  # absolute
    rotation_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    rotation_deg: float = 0.0

    def targets(self, x_m0: np.ndarray, r_virtual0: np.ndarray) -> Targets:
        """x_d and R~_d = Rot(axis, deg) . R~(0) of this set-point, for the grasp frame given."""
        x_d = self.x if self.x is not None else x_m0 + (self.x_offset if self.x_offset is not None else 0.0)
        return Targets(x_d, rotation_about(self.rotation_axis, self.rotation_deg) @ r_virtual0)


@dataclass(frozen=True)
class Disturbance:
    """A constant wrench on the object from t for duration (world frame, at its centre of mass)."""

    t: float
    duration: float
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    torque: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def wrench(self) -> np.ndarray:
        return np.concatenate([self.force, self.torque])


@dataclass(frozen=True)
class Change:
    """Settings switched at t: some gains (the others stay), some terms, the steering, gravity, and
    the app's speed (which a headless run ignores). None: not changed."""

    t: float
    gains: dict | None = None  # gain name -> value (a number or an array)
    terms: dict | None = None  # term name -> on
    steer: str | None = None
    gravity: tuple | None = None  # the vector [m/s^2]
    speed: float | None = None

    def apply(self, backend) -> None:
        if self.gains:
            backend.set_gains(backend.gains.replace(**self.gains))
        if self.terms:
            backend.set_terms(dataclasses.replace(backend.terms, **self.terms))
        if self.steer is not None:
            backend.set_steer(self.steer)
        if self.gravity is not None:
            backend.set_gravity(np.asarray(self.gravity, dtype=float))


@dataclass(frozen=True)
class Scenario:
    name: str
    keyframe: str
    duration: float
    gravity: bool | tuple  # False, True (-z), or a vector (m/s^2)
    gains: Gains
    setpoints: tuple[Setpoint, ...]
    source: str = "<memory>"
    disturbances: tuple[Disturbance, ...] = ()
    terms: Terms | None = None  # None: the backend keeps the terms it has
    steer: str | None = None  # [terms] steer: "virtual" (the paper's) or "object" (control/steer.py); None: kept
    changes: tuple[Change, ...] = ()  # [[change]]: settings switched along the way

    @property
    def gravity_vector(self) -> np.ndarray:
        """Gravity as a vector [m/s^2] (zero when off)."""
        return gravity_of(self.gravity)

    def setpoint_at(self, t: float) -> Setpoint | None:
        """The set-point in force at time t (None before the first: hold the grasp frame)."""
        current = None
        for sp in self.setpoints:
            if sp.t <= t + 1e-12:
                current = sp
        return current


def step_of(t: float, dt: float) -> int:
    """The first physics step at or after time t (steps of dt from 0)."""
    return max(0, math.ceil(t / dt - 1e-9))


class Pushes:
    """Constant wrenches on the object, each from its start step to its end step."""

    def __init__(self, spans=()) -> None:
        self.spans = list(spans)  # (start step, end step, wrench (6,))

    def wrench_at(self, step: int) -> np.ndarray:
        """The sum of the wrenches in force over the step that starts at `step`."""
        total = np.zeros(6)
        for start, end, wrench in self.spans:
            if start <= step < end:
                total += wrench
        return total

    def steps_to_next_change(self, step: int) -> int | None:
        changes = [s for start, end, _ in self.spans for s in (start, end) if s > step]
        return min(changes) - step if changes else None

    def add(self, start: int, end: int, wrench) -> None:
        self.spans.append((start, end, np.asarray(wrench, dtype=float)))

    def forget_after(self, step: int) -> None:
        """Drop the pushes that start after `step` (a branch discards that future)."""
        self.spans = [span for span in self.spans if span[0] <= step]


class Timeline:
    """A scenario's set-points as events on the physics-step grid, from the step it starts at.

    The one implementation of "running a scenario" that `blindgrasp run` and the app share: the
    caller steps the backend at most `steps_to_next_event()` at a time and calls `apply()` at each
    boundary, so every event lands on the first step at or after its time whatever the chunking.
    """

    def __init__(self, scenario: Scenario, grasp_frame, dt: float, start_step: int = 0) -> None:
        self.scenario, self.grasp_frame, self.dt, self.start_step = scenario, grasp_frame, dt, start_step
        self._events = [(start_step + step_of(sp.t, dt), sp) for sp in scenario.setpoints]
        self.end_step = start_step + step_of(scenario.duration, dt)
        self._next = 0  # index of the next event to apply
        self._changes = [(start_step + step_of(c.t, dt), c) for c in scenario.changes]
        self._next_change = 0
        self.applied_changes: list[Change] = []  # the changes the last apply() made
        self.active: Setpoint | None = None
        self.pushes = Pushes(
            [
                (start_step + step_of(d.t, dt), start_step + step_of(d.t + d.duration, dt), d.wrench)
                for d in scenario.disturbances
            ]
        )

    def apply(self, backend, extra: Pushes | None = None) -> Targets | None:
        """Apply every set-point due at backend.steps, and the disturbances in force from it on
        (with `extra`'s: the app's taps); returns the targets set (None if none)."""
        wrench = self.pushes.wrench_at(backend.steps)
        backend.set_push_wrench(wrench if extra is None else wrench + extra.wrench_at(backend.steps))
        self.applied_changes = []
        while self._next_change < len(self._changes) and self._changes[self._next_change][0] <= backend.steps:
            change = self._changes[self._next_change][1]
            self._next_change += 1
            change.apply(backend)
            self.applied_changes.append(change)
        targets = None
        while self._next < len(self._events) and self._events[self._next][0] <= backend.steps:
            self.active = self._events[self._next][1]
            self._next += 1
            targets = self.active.targets(*self.grasp_frame)
        if targets is not None:
            backend.set_targets(targets)
        return targets

    def skip_until(self, step: int) -> None:
        """Count the set-points due at or before `step` as applied (resuming a run recorded there)."""
        while self._next < len(self._events) and self._events[self._next][0] <= step:
            self.active = self._events[self._next][1]
            self._next += 1
        while self._next_change < len(self._changes) and self._changes[self._next_change][0] <= step:
            self._next_change += 1

    def steps_to_next_event(self, step: int, extra: Pushes | None = None) -> int | None:
        """Physics steps from `step` to the next event (a set-point, a disturbance of its own or
        of `extra` starting or ending, or the end), None once finished."""
        due = [s for s, _ in self._events[self._next :] if s > step] + ([self.end_step] if self.end_step > step else [])
        due += [s for s, _ in self._changes[self._next_change :] if s > step]
        for pushes in (self.pushes, extra) if extra is not None else (self.pushes,):
            push = pushes.steps_to_next_change(step)
            due += [step + push] if push is not None else []
        return min(due) - step if due else None

    def elapsed(self, step: int) -> float:
        """Simulated seconds since the timeline started."""
        return (step - self.start_step) * self.dt

    def finished(self, step: int) -> bool:
        return step >= self.end_step


SHOWN_CHARS = 80  # of a bad value in an error message: a million-element list is not echoed whole


def shown(value) -> str:
    """A value as an error message shows it: its repr, cut to SHOWN_CHARS (with its length when cut)."""
    text = repr(value)
    if len(text) <= SHOWN_CHARS:
        return text
    size = f", {len(value)} items" if isinstance(value, list | dict | str) else ""
    return f"{text[:SHOWN_CHARS]}... ({len(text)} characters{size})"


def _fail(src: str, fieldname: str, expected: str, got=None) -> ScenarioError:
    got = "" if got is None else f", got {shown(got)}"
    return ScenarioError(f"{src}: field '{fieldname}': expected {expected}{got}")


def _number(src, name, value, lo=-math.inf, hi=math.inf, lo_open=False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(src, name, "a number", value)
    try:
        value = float(value)
    except OverflowError:  # an integer of hundreds of digits
        raise _fail(src, name, f"a finite number in [{lo:g}, {hi:g}]", value) from None
    if not math.isfinite(value) or value < lo or value > hi or (lo_open and value == lo):
        bound = f"({lo:g}, {hi:g}]" if lo_open else f"[{lo:g}, {hi:g}]"
        raise _fail(src, name, f"a finite number in {bound}", value)
    return value


def _vector(src, name, value, n=3, bound=math.inf) -> np.ndarray:
    if not isinstance(value, list) or len(value) != n:
        raise _fail(src, name, f"a list of {n} numbers", value)
    return np.array([_number(src, f"{name}[{i}]", v, -bound, bound) for i, v in enumerate(value)])


def _gains(src: str, table) -> Gains:
    if not isinstance(table, dict):
        raise _fail(src, "gains", "a table [gains]", table)
    changes = {}
    for key, value in table.items():
        if key not in GAIN_SIZES:
            raise _fail(src, f"gains.{key}", f"one of {', '.join(GAIN_SIZES)}", key)
        n = GAIN_SIZES[key]
        if n == 1:
            changes[key] = _number(src, f"gains.{key}", value)
        elif isinstance(value, list):
            changes[key] = _vector(src, f"gains.{key}", value, n)
        else:
            changes[key] = np.full(n, _number(src, f"gains.{key}", value))
    try:
        return Gains(**changes)
    except ConfigError as exc:
        raise ScenarioError(f"{src}: {exc}") from None


def _terms(src: str, table) -> tuple[Terms | None, str | None]:
    """The [terms] table: its switches (None if it sets none) and its steer (None if not set)."""
    if not isinstance(table, dict):
        raise _fail(src, "terms", "a table [terms]", table)
    switches = {k: v for k, v in table.items() if k != "steer"}
    steer = table.get("steer")
    if steer is not None and steer not in STEER_MODES:
        raise _fail(src, "terms.steer", f"one of {', '.join(repr(m) for m in STEER_MODES)}", steer)
    for key, value in switches.items():
        if key not in TERM_KEYS:
            raise _fail(src, f"terms.{key}", f"one of {', '.join(TERM_KEYS + ('steer',))}", key)
        if not isinstance(value, bool):
            raise _fail(src, f"terms.{key}", "true or false", value)
    return (Terms(**switches) if switches else None), steer


def _entry(src: str, kind: str, k: int, table, keys) -> str:
    """Check that the k-th [[kind]] is a table with known keys only; its name in messages."""
    where = f"{kind}[{k}]"
    if not isinstance(table, dict):
        raise _fail(src, where, f"a table [[{kind}]]", table)
    unknown = set(table) - keys
    if unknown:
        raise _fail(src, f"{where}.{sorted(unknown)[0]}", f"one of {', '.join(sorted(keys))}")
    return where


@functools.cache
def grasp_centre(keyframe: str, mjcf: Path = HAND_XML) -> np.ndarray:
    """x_M(0) at a keyframe: the centre of the three fingertip centres, which a set-point's x_offset
    is relative to and an absolute x is kept near (Pinocchio's kinematics, on the first absolute x)."""
    from blindgrasp.control.kinematics import NQ, HandKinematics

    key = next(k for k in ET.parse(mjcf).getroot().iter("key") if k.get("name") == keyframe)
    q = np.array(key.get("qpos").split(), dtype=float)[:NQ]
    centre = HandKinematics(mjcf).tips_pinocchio(q).x0.mean(axis=0)
    centre.flags.writeable = False
    return centre


def _absolute_x(src: str, where: str, value, keyframe: str) -> np.ndarray:
    """An absolute set-point x [m]: within TARGET_LIMIT_OFFSET_M of x_M(0) along each axis, as an
    x_offset is (a point a metre away is no target of this hand; it was run, and dropped)."""
    x = _vector(src, f"{where}.x", value, bound=1.0)
    centre = grasp_centre(keyframe)
    for i, (v, c) in enumerate(zip(x, centre, strict=True)):
        lo, hi = c - TARGET_LIMIT_OFFSET_M, c + TARGET_LIMIT_OFFSET_M
        if not lo <= v <= hi:
            raise _fail(
                src,
                f"{where}.x[{i}]",
                f"a point within {TARGET_LIMIT_OFFSET_M * 1e3:g} mm of the grasp's x_M(0) along each axis, as "
                f"x_offset is: a number in [{lo:.4f}, {hi:.4f}] m",
                value[i],
            )
    return x


def _setpoint(src: str, k: int, table, keyframe: str = "paper") -> Setpoint:
    where = _entry(src, "setpoint", k, table, SETPOINT_KEYS)
    if "t" not in table:
        raise _fail(src, f"{where}.t", "a time in s (required)")
    if "x" in table and "x_offset" in table:
        raise _fail(src, where, "either x_offset or x, not both")
    axis = np.array([0.0, 0.0, 1.0])
    if "rotation_axis" in table:
        axis = _vector(src, f"{where}.rotation_axis", table["rotation_axis"])
        if np.linalg.norm(axis) < 1e-12:
            raise _fail(src, f"{where}.rotation_axis", "a non-zero axis", table["rotation_axis"])
    return Setpoint(
        t=_number(src, f"{where}.t", table["t"], 0.0, MAX_DURATION),
        x_offset=(
            _vector(src, f"{where}.x_offset", table["x_offset"], bound=TARGET_LIMIT_OFFSET_M)
            if "x_offset" in table
            else None
        ),
        x=_absolute_x(src, where, table["x"], keyframe) if "x" in table else None,
        rotation_axis=axis,
        rotation_deg=_number(
            src, f"{where}.rotation_deg", table.get("rotation_deg", 0.0), -TARGET_LIMIT_TURN_DEG, TARGET_LIMIT_TURN_DEG
        ),
    )


def _disturbance(src: str, k: int, table) -> Disturbance:
    where = _entry(src, "disturbance", k, table, DISTURBANCE_KEYS)
    for key in ("t", "duration"):
        if key not in table:
            raise _fail(src, f"{where}.{key}", "a time in s (required)")
    if "force" not in table and "torque" not in table:
        raise _fail(src, where, "a force or a torque (or both)")
    return Disturbance(
        t=_number(src, f"{where}.t", table["t"], 0.0, MAX_DURATION),
        duration=_number(src, f"{where}.duration", table["duration"], 0.0, MAX_DURATION, lo_open=True),
        force=_vector(src, f"{where}.force", table.get("force", [0.0, 0.0, 0.0]), bound=MAX_FORCE_N),
        torque=_vector(src, f"{where}.torque", table.get("torque", [0.0, 0.0, 0.0]), bound=MAX_TORQUE_NM),
    )


def _change(src: str, k: int, table) -> Change:
    where = _entry(src, "change", k, table, CHANGE_KEYS)
    if "t" not in table:
        raise _fail(src, f"{where}.t", "a time in s (required)")
    gains = None
    if "gains" in table:
        parsed = _gains(f"{src}: {where}", table["gains"])
        gains = {key: getattr(parsed, key) for key in table["gains"]}
    terms, steer = _terms(f"{src}: {where}", table["terms"]) if "terms" in table else (None, None)
    switched = None if terms is None else {key: getattr(terms, key) for key in table["terms"] if key != "steer"}
    gravity = None
    if "gravity" in table:
        gravity = tuple(float(g) for g in gravity_of(_gravity(src, table["gravity"])))
    speed = None
    if "speed" in table:
        speed = _number(src, f"{where}.speed", table["speed"], *SPEED_RANGE)
    return Change(_number(src, f"{where}.t", table["t"], 0.0, MAX_DURATION), gains, switched, steer, gravity, speed)


def _gravity(src: str, value) -> bool | tuple:
    if isinstance(value, bool):
        return value
    if isinstance(value, list):
        return tuple(_vector(src, "gravity", value, bound=MAX_GRAVITY))
    raise _fail(src, "gravity", "true, false, or a vector [gx, gy, gz] in m/s^2", value)


def parse_scenario(data: dict, src: str = "<memory>") -> Scenario:
    unknown = set(data) - TOP_KEYS
    if unknown:
        raise _fail(src, sorted(unknown)[0], f"one of {', '.join(sorted(TOP_KEYS))}")
    name = data.get("name")
    if not isinstance(name, str) or not name or not name.isprintable() or len(name) > 200:
        raise _fail(src, "name", "a non-empty string of at most 200 printable characters", name)
    keyframe = data.get("keyframe", "paper")
    if not isinstance(keyframe, str) or keyframe not in keyframes():
        raise _fail(src, "keyframe", f"the name of a keyframe in assets/hand.xml ({', '.join(keyframes())})", keyframe)
    if "duration" not in data:
        raise _fail(src, "duration", "a duration in s (required)")
    duration = _number(src, "duration", data["duration"], 0.0, MAX_DURATION, lo_open=True)
    gravity = _gravity(src, data.get("gravity", False))
    gains = _gains(src, data["gains"]) if "gains" in data else Gains()
    raw = data.get("setpoint", [])
    if not isinstance(raw, list):
        raise _fail(src, "setpoint", "an array of tables [[setpoint]]", raw)
    setpoints = tuple(_setpoint(src, k, sp, keyframe) for k, sp in enumerate(raw))
    for k in range(1, len(setpoints)):
        if setpoints[k].t <= setpoints[k - 1].t:
            raise _fail(
                src, f"setpoint[{k}].t", f"a time after setpoint[{k - 1}].t = {setpoints[k - 1].t:g}", setpoints[k].t
            )
    raw = data.get("disturbance", [])
    if not isinstance(raw, list):
        raise _fail(src, "disturbance", "an array of tables [[disturbance]]", raw)
    disturbances = tuple(_disturbance(src, k, d) for k, d in enumerate(raw))
    terms, steer = _terms(src, data["terms"]) if "terms" in data else (None, None)
    raw = data.get("change", [])
    if not isinstance(raw, list):
        raise _fail(src, "change", "an array of tables [[change]]", raw)
    changes = tuple(_change(src, k, c) for k, c in enumerate(raw))
    for k in range(1, len(changes)):
        if changes[k].t <= changes[k - 1].t:
            raise _fail(src, f"change[{k}].t", f"a time after change[{k - 1}].t = {changes[k - 1].t:g}", changes[k].t)
    return Scenario(name, keyframe, duration, gravity, gains, setpoints, src, disturbances, terms, steer, changes)


@functools.cache
def keyframes(mjcf: Path = HAND_XML) -> tuple[str, ...]:
    """The keyframe names of the MJCF (the postures a scenario may start from)."""
    return tuple(k.get("name") for k in ET.parse(mjcf).getroot().iter("key") if k.get("name"))


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """A path as given, else assets/scenarios/NAME.toml."""
    return packaged(SCENARIOS, name_or_path)


def available_scenarios() -> list[str]:
    return packaged_names(SCENARIOS)


def load_scenario_table(name_or_path: str | Path) -> tuple[dict, str]:
    """A scenario file's TOML table, unchecked, and the path it came from."""
    path = resolve_scenario_path(name_or_path)
    try:
        found = path.is_file()
    except OSError as exc:  # such as /proc/1/cwd/...: not even looked at
        raise ScenarioError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not found:
        known = ", ".join(available_scenarios())
        raise ScenarioError(f"{path}: no such scenario file (known scenarios: {known})")
    return read_toml(path, ScenarioError), str(path)


def read_toml(path: Path, error: type[ConfigError]) -> dict:
    """A TOML file's table; `error` (one line) for a file that cannot be read or is not TOML. A UTF-8
    byte-order mark (as some Windows editors write) is allowed."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not a TOML file") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not valid TOML: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise error(f"{path}: not valid TOML: nested too deep") from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    return parse_scenario(*load_scenario_table(name_or_path))


def scenario_toml(table: dict) -> str:
    """A scenario's TOML table as the text of a scenario file (load_scenario reads it back to the
    same table). Numbers stay Python floats and ints, so the file reproduces the run exactly."""
    import tomli_w

    return tomli_w.dumps(table)
