"""Save and open: your steering as a scenario TOML, and a whole session as one data-only file.

A session file is a NumPy .npz (a zip of .npy arrays, read with allow_pickle=False: opening it
runs no code) holding the history's columns as they were recorded (each model's float64 full
state among them) and one `meta` entry, the UTF-8 bytes of a JSON object: the format and its
version, the models, the scenario and the steering (scenario TOML texts), the settings in force,
the speed, the branches. Opened again (`blindgrasp serve --open FILE`, `blindgrasp.load`), the
history is put back and shown at its last instant, paused: scrub, replay, and Resume from here
at any saved instant runs on from that instant's full state, bit for bit as the run that never
stopped (a test).
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blindgrasp.control.errors import ConfigError

SESSION_FORMAT = "blindgrasp-session"
SESSION_VERSION = 1
SESSION_SUFFIX = ".bgsession"
MAX_SESSION_BYTES = 2 << 30  # a file larger than this is not one of ours (3 minutes of history is ~100 MB)


class SessionError(ConfigError):
    """A file that is not a session of this version, or is damaged (one line: what and why)."""


def is_session_path(path) -> bool:
    """Whether `path` names a session file: its suffix, or a zip's first bytes where a scenario's
    TOML text would be."""
    if not isinstance(path, str | Path):
        return False
    path = Path(path)
    if path.suffix == SESSION_SUFFIX:
        return True
    try:
        with path.open("rb") as f:
            return path.suffix != ".toml" and f.read(4) == b"PK\x03\x04"
    except OSError:
        return False


def steering_toml(state, name: str = "my steering") -> tuple[str, list[str]]:
    """The steering since the last reset as a scenario's TOML text (checked to load back), and
    what it could not keep (the push gizmo's spring). On the simulation thread (it reads the state)."""
    from blindgrasp.sim.scenario import parse_scenario, scenario_toml

    table = state.steering.table(name, state.sim_t, state.backend.grasp_frame)
    text = scenario_toml(table)
    parse_scenario(__import__("tomllib").loads(text), name)  # a ScenarioError here: not offered at all
    return text, sorted(state.steering.inexact)


# -- sessions ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Session:
    """A session file's contents: meta (the JSON object) and the history's columns."""

    meta: dict
    columns: dict[str, np.ndarray]

    @property
    def models(self) -> list[str]:
        return list(self.meta["models"])

    def scenario(self):
        """The scenario the session ran (None: none)."""
        from blindgrasp.sim.scenario import parse_scenario

        text = self.meta.get("scenario_toml")
        return None if text is None else parse_scenario(__import__("tomllib").loads(text), self.meta["source"])


def session_bytes(state) -> bytes:
    """The session of the loop's state as a file's bytes (on the simulation thread)."""
    return pack_session(session_parts(state))


def session_parts(state) -> tuple[dict, dict]:
    """What a session file holds, copied from the loop's state (on the simulation thread): its
    meta and the history's columns."""
    import blindgrasp
    from blindgrasp.sim.scenario import scenario_toml

    recording = state.recording
    if len(recording) < 1:
        raise SessionError("nothing recorded yet")
    columns = recording.data()
    steering, inexact = steering_toml(state)
    meta = {
        "format": SESSION_FORMAT,
        "version": SESSION_VERSION,
        "blindgrasp": blindgrasp.__version__,
        "models": list(state.models),
        "dt": {name: float(b.dt) for name, b in state.models.items()},
        "control_every": {name: int(getattr(b, "control_every", 1)) for name, b in state.models.items()},
        "scenario_toml": None if state.scenario is None else scenario_toml(scenario_table(state.scenario)),
        "source": getattr(state.scenario, "source", "<memory>"),
        "steering_toml": steering,
        "steering_inexact": inexact,
        "speed": float(state.speed),
        "branches": [float(b) for b in state.history.branches],
        "t": float(state.t),
        "columns": {k: [list(v.shape), str(v.dtype)] for k, v in columns.items()},
    }
    return meta, columns


def pack_session(parts: tuple[dict, dict]) -> bytes:
    """A session's meta and columns as the file's bytes (any thread)."""
    meta, columns = parts
    buffer = io.BytesIO()
    arrays = {_entry(k): np.ascontiguousarray(v) for k, v in columns.items()}
    meta_bytes = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
    np.savez_compressed(buffer, meta=meta_bytes, **arrays)
    return buffer.getvalue()


def _entry(column: str) -> str:
    return "col_" + column.replace(":", "__")


def read_session(path: str | Path) -> Session:
    """A session file, checked: SessionError (one line) for anything else."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if not path.is_file():
            raise SessionError(f"{path}: not a file")
    except OSError as exc:
        raise SessionError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if size > MAX_SESSION_BYTES:
        raise SessionError(f"{path}: {size} bytes, larger than any session ({MAX_SESSION_BYTES} at most)")
    try:
        with np.load(path, allow_pickle=False) as npz:
            if "meta" not in npz.files:
                raise SessionError(f"{path}: not a blindgrasp session (no meta entry)")
            meta = json.loads(npz["meta"].tobytes().decode("utf-8"))
            _check_meta(path, meta)
            columns = {}
            for name, (shape, dtype) in meta["columns"].items():
                key = _entry(name)
                if key not in npz.files:
                    raise SessionError(f"{path}: damaged: column {name!r} is missing")
                array = npz[key]
                if list(array.shape) != list(shape) or str(array.dtype) != dtype:
                    raise SessionError(f"{path}: damaged: column {name!r} is {array.shape} {array.dtype}")
                columns[name] = array
    except SessionError:
        raise
    except (OSError, ValueError, EOFError, KeyError, TypeError, zipfile.BadZipFile, UnicodeDecodeError) as exc:
        raise SessionError(
            f"{path}: not a blindgrasp session, or damaged ({type(exc).__name__}: {_short(exc)})"
        ) from None
    except Exception as exc:  # zlib errors, a struct error in a damaged zip: any other is damage too
        raise SessionError(f"{path}: damaged ({type(exc).__name__}: {_short(exc)})") from None
    session = Session(meta, columns)
    try:
        session.scenario()
    except ConfigError as exc:
        raise SessionError(f"{path}: its scenario is not valid: {_short(exc)}") from None
    return session


def _short(exc: Exception) -> str:
    return " ".join(str(exc).split())[:160]


def _check_meta(path: Path, meta) -> None:
    if not isinstance(meta, dict) or meta.get("format") != SESSION_FORMAT:
        raise SessionError(f"{path}: not a blindgrasp session")
    if meta.get("version") != SESSION_VERSION:
        raise SessionError(
            f"{path}: a session of format version {meta.get('version')!r}; this blindgrasp reads version "
            f"{SESSION_VERSION} only"
        )
    models = meta.get("models")
    columns = meta.get("columns")
    if not isinstance(models, list) or not models or not all(m in ("mujoco", "paper") for m in models):
        raise SessionError(f"{path}: damaged: models {models!r}")
    dt, every = meta.get("dt"), meta.get("control_every", {})
    for name in models:
        step = dt.get(name) if isinstance(dt, dict) else None
        if isinstance(step, bool) or not isinstance(step, float) or not 1e-5 <= step <= 1e-3:
            raise SessionError(f"{path}: damaged: the step of {name!r} is {step!r}")
        n = every.get(name, 1) if isinstance(every, dict) else None
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 100:
            raise SessionError(f"{path}: damaged: control_every of {name!r} is {n!r}")
    if not isinstance(columns, dict) or "t" not in columns:
        raise SessionError(f"{path}: damaged: no columns")
    for name, spec in columns.items():
        if not (isinstance(spec, list) and len(spec) == 2 and isinstance(spec[0], list) and isinstance(spec[1], str)):
            raise SessionError(f"{path}: damaged: column {name!r}")
        if spec[1] not in ("float64", "float32"):
            raise SessionError(f"{path}: damaged: column {name!r} of type {spec[1]!r}")


def scenario_table(scenario) -> dict:
    """A loaded scenario as a TOML table that parses back to it (sessions keep the scenario they ran)."""
    from blindgrasp.app.loop.steering import gains_table, setpoint_table, terms_table
    from blindgrasp.sim.scenario import grasp_centre

    table: dict = {
        "name": scenario.name,
        "keyframe": scenario.keyframe,
        "duration": float(scenario.duration),
        "gravity": [float(g) for g in scenario.gravity_vector],
        "gains": gains_table(scenario.gains),
    }
    terms = {} if scenario.terms is None else terms_table(scenario.terms)
    if scenario.steer is not None:
        terms["steer"] = scenario.steer
    if terms:
        table["terms"] = terms
    setpoints = []
    for sp in scenario.setpoints:
        entry = {"t": float(sp.t)}
        if sp.x is not None:
            entry["x"] = [float(v) for v in sp.x]
        elif sp.x_offset is not None:
            entry["x_offset"] = [float(v) for v in sp.x_offset]
        entry["rotation_axis"] = [float(v) for v in sp.rotation_axis]
        entry["rotation_deg"] = float(sp.rotation_deg)
        setpoints.append(entry)
    table["setpoint"] = setpoints
    if scenario.disturbances:
        table["disturbance"] = [
            {"t": d.t, "duration": d.duration, "force": d.force.tolist(), "torque": d.torque.tolist()}
            for d in scenario.disturbances
        ]
    if scenario.changes:
        table["change"] = [_change_table(c) for c in scenario.changes]
    del grasp_centre, setpoint_table
    return table


def _change_table(change) -> dict:
    entry: dict = {"t": change.t}
    if change.gains:
        entry["gains"] = {k: (np.asarray(v).tolist() if np.ndim(v) else float(v)) for k, v in change.gains.items()}
    terms = dict(change.terms or {})
    if change.steer is not None:
        terms["steer"] = change.steer
    if terms:
        entry["terms"] = terms
    if change.gravity is not None:
        entry["gravity"] = list(change.gravity)
    if change.speed is not None:
        entry["speed"] = change.speed
    return entry


def session_models(session: Session) -> dict:
    """The models a session ran, with its steps."""
    from blindgrasp.sim.backends import make_backend

    every = session.meta.get("control_every", {})
    return {name: make_backend(name, session.meta["dt"][name], every.get(name, 1)) for name in session.models}
