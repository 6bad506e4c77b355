"""Lessons (assets/lessons/*.toml): a guided path through the paper, chapter by chapter.

    name = "squeeze"                    # the file's name; `blindgrasp serve --lesson squeeze`
    title = "The squeeze u_s alone"
    [[chapter]]
    title = "Only the squeeze"
    text = "... markdown ..."           # a short text for the class (app/web/markdown.py: no HTML,
    question = "..."                    #   links or images); optional: a question to the class
    scenario = "hold"                   # optional: the packaged scenario (or a path) it starts from
    duration = 3.0                      # s; optional over a scenario: keyframe, gravity, [gains],
    [chapter.gains]                     #   [terms], [[setpoint]], [[disturbance]] as in a scenario
    f_d = 2.0                           #   file (sim/scenario.py); gains and terms are merged over
    [chapter.terms]                     #   the scenario's, set-points and disturbances replace its
    u_x = false                         #   own; without a scenario, duration is required
    speed = 1.0                         # x real time (optional, default 1)
    camera = "Front"                    # optional: a camera preset (app/web/scene.py VIEWS)
    [chapter.display]                   # optional: forces, traces, trails, magnify (default false)
    forces = true
    [[chapter.action]]                  # optional, done in order once the chapter has started:
    run = true                          #   the timeline from its start (a later run: play on)
    [[chapter.action]]
    pause = 2.0                         #   pause at the first 10 ms sample at or after t [s]
    [[chapter.action]]
    replay = [0.8, 1.6]                 #   replay [t0, t1] (once the present is past t1) ...
    speed = 0.25                        #   ... at this speed (default 0.25x)
    [[chapter.action]]
    tap = [2.0, 0.0, 0.0]               #   a push of the timeline [N] (the controller is not told),
    t = 0.5                             #   at t [s], for seconds (default 50 ms); torque = [..] N m
    [[chapter.action]]
    magnify = true                      #   the mismatch drawn ten times larger (on or off)
    [[chapter.action]]
    branch = 1.0                        #   back to t [s] (once the present is past it), other
    gains = { f_d = 2.0 }               #   gains, and run on from there (Resume from here)

Starting a chapter always does the same: one batch of commands on the simulation thread (the
scenario loaded with every term switch stated, the speed, the timeline from its start or a
reset), the display switches, then the actions in order, each waiting on the simulated time
(never on the wall clock): the same chapter always gives the same motion. Every field is
checked; an error names the file, the field and what was expected; unknown keys are refused. A
lesson has at most MAX_CHAPTERS (200) chapters and 64 kB of text in them, and its file is at most
64 kB: checked before the file's TOML or any chapter is parsed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.view import DISPLAY_KEYS
from blindgrasp.control.errors import ConfigError
from blindgrasp.control.gains import GAIN_SIZES, TERM_NAMES, Terms
from blindgrasp.control.paths import LESSONS, packaged, packaged_names
from blindgrasp.sim.backends.push import TAP_S
from blindgrasp.sim.scenario import (
    MAX_DURATION,
    Scenario,
    ScenarioError,
    _fail,
    _number,
    _vector,
    load_scenario_table,
    parse_scenario,
    read_toml,
)
from blindgrasp.sim.views import VIEWS

TOP_KEYS = {"name", "title", "chapter"}
SCENARIO_KEYS = {"keyframe", "duration", "gravity", "gains", "terms", "setpoint", "disturbance"}
CHAPTER_KEYS = {"title", "text", "question", "scenario", "speed", "camera", "display", "action"} | SCENARIO_KEYS

ACTION_KEYS = {
    "run": set(),
    "pause": set(),
    "replay": {"speed"},
    "tap": {"t", "seconds", "torque"},
    "magnify": set(),
    "branch": {"gains"},
}
MAX_TITLE, MAX_TEXT = 120, 3000  # characters
MAX_CHAPTERS = 200  # in one lesson
MAX_LESSON_BYTES = 64 * 1024  # a lesson file; and the text of its chapters (titles, texts, questions)
MIN_REPLAY_WALL_S = 0.2  # a replay shorter than this on the wall clock would not be seen


class LessonError(ConfigError):
    """A lesson file is missing or wrong; the message names the file and the field."""


@dataclass(frozen=True)
class Action:
    kind: str  # one of ACTION_KEYS
    t: float = 0.0  # pause, branch, tap: the time [s]; replay: t0
    until: float = 0.0  # replay: t1
    speed: float = cmd.REPLAY_SPEED  # replay
    on: bool = True  # magnify
    gains: tuple = ()  # branch: (name, value) pairs
    force: tuple = (0.0, 0.0, 0.0)  # tap [N]
    torque: tuple = (0.0, 0.0, 0.0)  # tap [N m]
    seconds: float = TAP_S  # tap


@dataclass(frozen=True)
class Chapter:
    title: str
    text: str
    question: str | None
    scenario: Scenario  # with the chapter's gains, terms (all stated), gravity, set-points, taps
    speed: float
    camera: str | None
    display: dict  # every DISPLAY_KEYS switch
    actions: tuple[Action, ...]

    @property
    def runs(self) -> bool:
        return any(a.kind == "run" for a in self.actions)

    @property
    def motion_s(self) -> float:
        """Simulated seconds the chapter shows: its timeline, or its last pause / branch."""
        times = [a.t for a in self.actions if a.kind in ("pause", "branch")]
        end = max(times) if times else self.scenario.duration
        branch = [a for a in self.actions if a.kind == "branch"]
        return end + (self.scenario.duration - branch[-1].t if branch else 0.0) if self.runs else 0.0


@dataclass(frozen=True)
class Lesson:
    name: str
    title: str
    chapters: tuple[Chapter, ...]
    source: str = "<memory>"


def _text(src: str, name: str, value, limit: int, required: bool = True) -> str | None:
    if value is None and not required:
        return None
    if not isinstance(value, str) or not value.strip() or len(value) > limit:
        raise _fail(src, name, f"a non-empty string of at most {limit} characters", value)
    return value.strip()


def _bool(src: str, name: str, value) -> bool:
    if not isinstance(value, bool):
        raise _fail(src, name, "true or false", value)
    return value


def _table(src: str, name: str, value, keys) -> dict:
    if not isinstance(value, dict):
        raise _fail(src, name, f"a table [{name}]", value)
    for key in value:
        if key not in keys:
            raise _fail(src, f"{name}.{key}", f"one of {', '.join(sorted(keys))}")
    return value


def _action(src: str, where: str, table) -> Action:
    if not isinstance(table, dict):
        raise _fail(src, where, "a table [[chapter.action]]", table)
    kinds = [k for k in table if k in ACTION_KEYS]
    if len(kinds) != 1:
        raise _fail(src, where, f"exactly one of {', '.join(ACTION_KEYS)}", sorted(table))
    kind = kinds[0]
    _table(src, where, table, {kind} | ACTION_KEYS[kind])
    value, field = table[kind], f"{where}.{kind}"
    if kind == "run":
        if value is not True:
            raise _fail(src, field, "true", value)
        return Action("run")
    if kind == "pause":
        return Action("pause", t=_number(src, field, value, 0.0, MAX_DURATION, lo_open=True))
    if kind == "magnify":
        return Action("magnify", on=_bool(src, field, value))
    if kind == "replay":
        t0, t1 = _vector(src, field, value, n=2, bound=MAX_DURATION)
        speed = _number(src, f"{where}.speed", table.get("speed", cmd.REPLAY_SPEED), cmd.MIN_SPEED, 4.0)
        if t0 < 0.0 or (t1 - t0) / speed < MIN_REPLAY_WALL_S:
            raise _fail(
                src,
                field,
                f"[t0, t1] with 0 <= t0 and at least {MIN_REPLAY_WALL_S:g} s of wall time at {speed:g}x",
                value,
            )
        return Action("replay", t=t0, until=t1, speed=speed)
    if kind == "tap":  # checked as the [[disturbance]] it becomes
        if "t" not in table:
            raise _fail(src, f"{where}.t", "a time in s (required)")
        return Action(
            "tap",
            t=table["t"],
            force=value,
            torque=table.get("torque", [0.0, 0.0, 0.0]),
            seconds=table.get("seconds", TAP_S),
        )
    gains = table.get("gains")  # branch
    if not isinstance(gains, dict) or not gains:
        raise _fail(src, f"{where}.gains", f"a table of gains to branch with ({', '.join(GAIN_SIZES)})", gains)
    for name, v in gains.items():
        try:
            cmd.SetGain(name, v)
        except ConfigError as exc:
            raise _fail(src, f"{where}.gains.{name}", f"a gain in its range ({exc})", v) from None
    return Action("branch", t=_number(src, field, value, 0.0, MAX_DURATION), gains=tuple(gains.items()))


def _chapter(src: str, k: int, table) -> Chapter:
    where = f"chapter[{k}]"
    if not isinstance(table, dict):
        raise _fail(src, where, "a table [[chapter]]", table)
    _table(src, where, table, CHAPTER_KEYS)
    title = _text(src, f"{where}.title", table.get("title"), MAX_TITLE)
    text = _text(src, f"{where}.text", table.get("text"), MAX_TEXT)
    question = _text(src, f"{where}.question", table.get("question"), MAX_TITLE * 4, required=False)
    raw = table.get("action", [])
    if not isinstance(raw, list):
        raise _fail(src, f"{where}.action", "an array of tables [[chapter.action]]", raw)
    actions = tuple(_action(src, f"{where}.action[{i}]", a) for i, a in enumerate(raw))
    # The scenario: the named one's table, the chapter's fields over it, every term switch stated
    # (a chapter never depends on what the one before left switched).
    base: dict = {}
    if "scenario" in table:
        name = table["scenario"]
        if not isinstance(name, str):
            raise _fail(src, f"{where}.scenario", "the name of a scenario (or a path)", name)
        try:
            base = load_scenario_table(name)[0]
        except ScenarioError as exc:
            raise LessonError(f"{src}: field '{where}.scenario': {exc}") from None
    elif "duration" not in table:
        raise _fail(src, f"{where}.duration", "a duration in s (required without a scenario)")
    merged = {**base, **{key: table[key] for key in SCENARIO_KEYS if key in table}}
    for key in ("gains", "terms"):
        if isinstance(base.get(key), dict) and isinstance(table.get(key), dict):
            merged[key] = {**base[key], **table[key]}
    terms = merged.get("terms", {})
    merged["terms"] = {**{n: getattr(Terms(), n) for n in TERM_NAMES}, **terms} if isinstance(terms, dict) else terms
    taps = [a for a in actions if a.kind == "tap"]
    if taps:
        merged["disturbance"] = list(merged.get("disturbance", [])) + [
            {"t": a.t, "duration": a.seconds, "force": a.force, "torque": a.torque} for a in taps
        ]
        actions = tuple(a for a in actions if a.kind != "tap")
    merged["name"] = f"{Path(src).stem}, chapter {k + 1}"
    try:
        scenario = parse_scenario(merged, f"{src}: {where}")
    except ScenarioError as exc:
        text_ = str(exc)
        if taps and "disturbance[" in text_:  # the taps are the chapter's actions: say so
            text_ += " (a tap action is a [[disturbance]] of the chapter's timeline)"
        raise LessonError(text_) from None
    speed = _number(src, f"{where}.speed", table.get("speed", 1.0), cmd.MIN_SPEED, cmd.MAX_SPEED)
    camera = table.get("camera")
    if camera is not None and camera not in VIEWS:
        raise _fail(src, f"{where}.camera", f"a camera preset ({', '.join(VIEWS)})", camera)
    display = _table(src, f"{where}.display", table.get("display", {}), set(DISPLAY_KEYS))
    display = {key: _bool(src, f"{where}.display.{key}", display.get(key, False)) for key in DISPLAY_KEYS}
    for i, a in enumerate(actions):
        if a.kind in ("pause", "replay", "branch") and not any(b.kind == "run" for b in actions[:i]):
            raise _fail(src, f"{where}.action", f"a run action before the {a.kind} (nothing moves until one)")
    return Chapter(title, text, question, scenario, speed, camera, display, actions)


def parse_lesson(data: dict, src: str = "<memory>") -> Lesson:
    """A lesson from its TOML table; LessonError naming `src` and the field when it is wrong."""
    try:
        unknown = set(data) - TOP_KEYS
        if unknown:
            raise _fail(src, sorted(unknown)[0], f"one of {', '.join(sorted(TOP_KEYS))}")
        name = data.get("name")
        if not isinstance(name, str) or not name or not name.isprintable() or len(name) > 60:
            raise _fail(src, "name", "a non-empty string of at most 60 printable characters", name)
        title = _text(src, "title", data.get("title"), MAX_TITLE)
        raw = data.get("chapter")
        if not isinstance(raw, list) or not raw:
            raise _fail(src, "chapter", "an array of at least one table [[chapter]]", raw)
        _check_size(src, raw)  # before any chapter is parsed (each loads a scenario)
        chapters = tuple(_chapter(src, k, c) for k, c in enumerate(raw))
    except ScenarioError as exc:  # the scenario module's helpers name file and field already
        raise LessonError(str(exc)) from None
    return Lesson(name, title, chapters, src)


def _check_size(src: str, raw: list) -> None:
    """At most MAX_CHAPTERS chapters and MAX_LESSON_BYTES of text in them (characters of their titles,
    texts and questions), counted on the raw tables."""
    if len(raw) > MAX_CHAPTERS:
        raise _fail(src, "chapter", f"at most {MAX_CHAPTERS} chapters in a lesson (split it into several)", len(raw))
    text = sum(
        len(c.get(key))
        for c in raw
        if isinstance(c, dict)
        for key in ("title", "text", "question")
        if isinstance(c.get(key), str)
    )
    if text > MAX_LESSON_BYTES:
        raise _fail(
            src,
            "chapter",
            f"at most {MAX_LESSON_BYTES:,} characters ({MAX_LESSON_BYTES // 1024} kB) of text in a lesson's "
            "chapters (titles, texts, questions; split it into several lessons)",
            text,
        )


def available_lessons() -> list[str]:
    return packaged_names(LESSONS)


def load_lesson(name_or_path: str | Path) -> Lesson:
    """A packaged lesson by name (assets/lessons/NAME.toml) or a lesson file by path."""
    path = packaged(LESSONS, name_or_path)
    try:
        found = path.is_file()
    except OSError as exc:
        raise LessonError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not found:
        raise LessonError(f"{path}: no such lesson file (known lessons: {', '.join(available_lessons())})")
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise LessonError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if size > MAX_LESSON_BYTES:  # before it is parsed at all
        raise LessonError(
            f"{path}: {size:,} bytes; a lesson file is at most {MAX_LESSON_BYTES // 1024} kB "
            f"({MAX_LESSON_BYTES:,} bytes): split it into several lessons"
        )
    return parse_lesson(read_toml(path, LessonError), str(path))


def lesson_minutes(lesson: Lesson, words_per_minute: float = 100.0, question_s: float = 60.0) -> float:
    """How long a lesson takes to present: each chapter's motion (its timeline at its speed, its
    replays) plus reading its text aloud at `words_per_minute` and `question_s` per question."""
    total = 0.0
    for chapter in lesson.chapters:
        motion = chapter.motion_s / chapter.speed
        motion += sum((a.until - a.t) / a.speed for a in chapter.actions if a.kind == "replay")
        words = len((chapter.text + " " + (chapter.question or "")).split())
        total += motion + 60.0 * words / words_per_minute + (question_s if chapter.question else 0.0)
    return total / 60.0
