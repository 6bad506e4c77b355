"""The status line's words, made from the loop's status code and its data (app/loop/status.py)."""

from __future__ import annotations

import dataclasses

from blindgrasp.app.loop.simloop import LoopView
from blindgrasp.app.loop.status import Code, Status
from blindgrasp.app.web.markdown import literal

LEVEL_MARK = {"ok": "", "note": "ℹ️ ", "warning": "⚠️ ", "error": "⛔ "}


def _state(running: bool) -> str:
    return "running" if running else "paused"


def _reset(s: Status) -> str:
    restored = f"; the scenario's gains are back ({', '.join(s.names)})" if s.names else ""
    return (f"reset: scenario '{s.name}' from its start" if s.name else "reset") + restored


WORDS = {
    Code.WAITING: lambda s: "waiting for the first viewer",
    Code.RUNNING: lambda s: "running",
    Code.PAUSED: lambda s: "paused",
    Code.PAUSED_AT: lambda s: f"paused at t = {s.t:.2f} s",
    Code.HISTORY_FULL: lambda s: f"{_state(s.running)}; the history keeps the last 3 minutes",
    Code.SLOW: lambda s: f"running, slower than asked: {s.value:.2f}x of {s.speed:g}x (this machine cannot keep up)",
    Code.RESET: _reset,
    Code.MODELS: lambda s: f"running {' and '.join(s.names)}" + (" side by side" if len(s.names) > 1 else ""),
    Code.SCENARIO_RUNNING: lambda s: f"running scenario '{s.name}'",
    Code.SCENARIO_PROGRESS: lambda s: f"scenario '{s.name}': {s.value:.2f} s of {s.seconds:g} s",
    Code.SCENARIO_FINISHED: lambda s: (
        f"scenario '{s.name}' finished; holding its last target"
        + ("" if s.running else ", paused at its end (Play runs on)")
    ),
    Code.TIMELINE_STOPPED: lambda s: "timeline stopped: target set by hand",
    Code.SHOWING: lambda s: f"showing t = {s.t:.2f} s of the history (Live returns, Resume from here branches)",
    Code.REPLAYING: lambda s: f"replaying from t = {s.t:.2f} s at {s.speed:g}x",
    Code.REPLAY_FINISHED: lambda s: (
        f"replay finished at t = {s.t:.2f} s (Live: back to the present, {_state(s.running)})"
    ),
    Code.STEP_AGAIN: lambda s: f"the set-point change at t = {s.t:.2f} s again, at {s.speed:g}x",
    Code.BRANCH: lambda s: f"branch from t = {s.t:.2f} s (the later history is discarded)",
    Code.TAP: lambda s: (
        f"t = {s.t:.3f} s: a tap of {s.value:.2g} {s.names[0]} for {s.seconds * 1e3:.0f} ms "
        "(the controller is not told)"
    ),
    Code.DETACHED: lambda s: f"t = {s.t:.3f} s: {', '.join(s.names)} lost contact",
    Code.RESIDUAL: lambda s: f"constraint residual {s.value:.1e}",
    Code.DROPPED: lambda s: f"{s.detail}. Paused; Reset starts again.",
    Code.TIP_THROUGH: lambda s: (
        f"{s.detail}: past what the soft-fingertip model describes. Paused; Reset starts again."
    ),
    Code.DIVERGED: lambda s: f"diverged: {s.detail}. Paused on the last good state; Reset recovers.",
    Code.REFUSED: lambda s: s.detail,
    Code.DRAWING_FAILED: lambda s: f"the page could not be drawn ({s.detail}); the server's log has the details",
}


def status_text(status: Status) -> str:
    """The status in words (one sentence)."""
    return WORDS[status.code](status)


def status_markdown(view: LoopView) -> str:
    """The status line as markdown: its words, with every text that came from elsewhere (a scenario's
    name from its file, an exception's message, a refusal's reason) shown literally, never as HTML."""
    status = view.status
    status = dataclasses.replace(
        status, name=literal(status.name), names=tuple(literal(n) for n in status.names), detail=literal(status.detail)
    )
    mode = {"live": "", "scrub": " (rewound)", "replay": " (replay)"}[view.mode]
    branch = ""
    if view.branches and view.status.code is not Code.BRANCH:  # (a branch's own status says where)
        branch = f" · branch from t = {view.branches[-1]:.2f} s"
    return f"**status**: {LEVEL_MARK[status.level]}{status_text(status)}{mode}{branch}"
