"""A run as a Rerun recording (.rrd, rerun-sdk 0.41, the optional extra blindgrasp[rerun]).

Everything is on one timeline, `sim_time` (a duration: seconds of simulated time), one row per
recorded sample. Entity paths (a second model, the app's "both", has the same under `<model>/`:
world/paper/object, plots/paper/f/index, ...):

- world/object          the cuboid: Boxes3D of the model's half sizes at (x, R), the true pose
- world/object_frame    the true frame (x, R), axes 30 mm
- world/virtual_frame   the virtual frame (x_M, R~) the controller builds (17), (19)-(21), axes 40 mm
- world/target          the target (x_d, R~_d), axes 20 mm
- world/estimated_frame the blind observer's estimate (x_est, R_est: control/observer.py), axes
                        28 mm, where the run recorded it (from the observer's start on)
- world/hand/tips       the fingertip spheres (Ellipsoids3D, radii r_j of the model) at x_0j
- world/hand/links      the links of the three flexion joints (9 segments, the model's capsule radii)
- world/contacts        the normal force of each fingertip on the object, an arrow from p_j along
                        -n_j of FORCE_SCALE m per N (magenta once the finger has let go, f_j <= 0)
- world/palm            the palm plane (static)
- plots/<array>/<part>  every series of trajectory.npz (sim/run.py TRAJECTORY) but t, as Scalars:
                        vectors by axis (plots/x_m/x), matrices by row and column (plots/R/01 is
                        R[0, 1]), q / qd / u by joint (plots/q/index_j2), f / dr by finger
                        (plots/f/thumb), push as fx fy fz tx ty tz. Units: m, rad, rad/s, N, N m.

The geometry is the model's (assets/hand.xml through MuJoCo, the links through the controller's
HandKinematics), never typed again here. The file is written whole or not at all.
"""

from __future__ import annotations

import importlib.util
import uuid
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from blindgrasp.control.errors import ConfigError
from blindgrasp.control.kinematics import FINGER_SLICES, FINGERS, TIP_GEOMS, HandKinematics
from blindgrasp.control.paths import HAND_XML
from blindgrasp.sim.output.atomic import write_atomic
from blindgrasp.sim.views import DETACHED_COLOR as DETACHED_RGB
from blindgrasp.sim.views import ESTIMATED_AXES, FIRST_VIEW, FORCE_SCALE, TARGET_AXES, TRUE_AXES, VIEWS, VIRTUAL_AXES
from blindgrasp.sim.views import FINGER_COLORS as FINGER_RGB

TIMELINE = "sim_time"
INSTALL = "pip install 'blindgrasp[rerun]'"
FINGER_COLORS = np.array([(*c, 255) for c in FINGER_RGB], dtype=np.uint8)  # RGBA
DETACHED_COLOR = (*DETACHED_RGB, 255)
EYE_OFFSET = 1.5 * VIEWS[FIRST_VIEW]  # m from the object at t = 0: the web app's first (three-quarter) view
AXES_M = {
    "object_frame": TRUE_AXES[0],
    "virtual_frame": VIRTUAL_AXES[0],
    "target": TARGET_AXES[0],
    "estimated_frame": ESTIMATED_AXES[0],
}
ESTIMATE_COLUMNS = ("x_est", "R_est")  # drawn when recorded (the observer's pose; NaN before it starts)
VECTOR_PARTS, PUSH_PARTS = ("x", "y", "z"), ("fx", "fy", "fz", "tx", "ty", "tz")
# What the 3-D scene draws: the arrays a run must have recorded (sim/run.py RECORDED + DRAWN).
SCENE_COLUMNS = ("t", "q", "x0", "x", "R", "x_m", "r_virtual", "x_d", "r_d", "f", "contact_point", "contact_normal")


class RerunMissing(ConfigError):
    """The optional extra blindgrasp[rerun] (rerun-sdk) is not installed."""


def available() -> bool:
    """Whether rerun-sdk can be imported (without importing it)."""
    try:
        return importlib.util.find_spec("rerun") is not None
    except (ImportError, ValueError):  # a blocked or broken module
        return False


def require_rerun():
    """The rerun module, or RerunMissing saying how to get it (check before a run, not after)."""
    try:
        import rerun
    except ImportError:
        raise RerunMissing(f"a Rerun recording needs rerun-sdk, which is not installed: {INSTALL}") from None
    return rerun


class Geometry:
    """What the scene draws of the model, read from the MJCF: the object's half sizes, the
    fingertip radii, each drawn link's capsule radius, the palm plane; and the kinematics."""

    def __init__(self, mjcf: Path | str = HAND_XML) -> None:
        import mujoco

        m = mujoco.MjModel.from_xml_path(str(mjcf))
        self.kinematics = HandKinematics(mjcf)
        self.half_size = m.geom("object_geom").size.copy()  # (3,)
        self.tip_radii = np.array([m.geom(g).size[0] for g in TIP_GEOMS])  # (3,)
        self.link_joints = [list(range(sl.stop - 3, sl.stop)) for sl in FINGER_SLICES]  # the flexion joints
        radii = []
        for joints in self.link_joints:
            for k in joints:
                body = m.jnt_bodyid[m.joint(self.kinematics.joint_names[k]).id]
                capsule = mujoco.mjtGeom.mjGEOM_CAPSULE
                capsules = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body and m.geom_type[g] == capsule]
                radii.append(m.geom_size[capsules[0], 0])
        self.link_radii = np.array(radii)  # (9,)
        palm = m.geom("palm")
        self.palm_centre, self.palm_half_size = palm.pos.copy(), np.array([*palm.size[:2], 1e-4])

    def link_segments(self, q: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """(n, 9, 2, 3): per sample, the segments joint -> joint -> fingertip centre of each finger."""
        out = np.empty((len(q), 9, 2, 3))
        for i in range(len(q)):
            origins = self.kinematics.joint_origins(np.asarray(q[i], dtype=float))
            for j, joints in enumerate(self.link_joints):
                points = [origins[k] for k in joints] + [x0[i, j]]
                for s in range(3):
                    out[i, 3 * j + s] = (points[s], points[s + 1])
        return out


def series_parts(name: str, shape: tuple[int, ...], joint_names) -> list[tuple[str, tuple]]:
    """(path part, index) of every scalar of an array of per-sample `shape`."""
    if name in ("q", "qd", "u"):
        return [(joint_names[i], (i,)) for i in range(shape[0])]
    if name in ("f", "dr"):
        return [(FINGERS[i], (i,)) for i in range(shape[0])]
    if name == "push":
        return [(PUSH_PARTS[i], (i,)) for i in range(shape[0])]
    if shape == (3,):
        return [(VECTOR_PARTS[i], (i,)) for i in range(3)]
    if len(shape) == 2:
        return [(f"{i}{j}", (i, j)) for i in range(shape[0]) for j in range(shape[1])]
    return [(str(i), (i,)) for i in range(int(np.prod(shape)))]


def log_model(rr, rec, data: dict[str, np.ndarray], key, geometry: Geometry, prefix: str, names) -> None:
    """One model's scene and plots; key(name) is its column in `data`."""
    t = np.asarray(data["t"], dtype=np.float64)
    n = len(t)
    times = [rr.TimeColumn(TIMELINE, duration=np.round(t * 1e9).astype("timedelta64[ns]"))]  # rounded, not cut
    col = {name: np.asarray(data[key(name)], dtype=np.float64) for name in SCENE_COLUMNS if name != "t"}
    w = f"world/{prefix}"
    if not prefix:
        rec.log(
            "world/palm",
            rr.Boxes3D(
                centers=[geometry.palm_centre],
                half_sizes=[geometry.palm_half_size],
                colors=[(80, 84, 92, 70)],
                fill_mode="solid",
            ),
            static=True,
        )
    rec.log(
        f"{w}object",
        rr.Boxes3D(half_sizes=[geometry.half_size], colors=[(90, 160, 240, 110)], fill_mode="solid"),
        static=True,
    )
    poses = {
        "object": ("x", "R"),
        "object_frame": ("x", "R"),
        "virtual_frame": ("x_m", "r_virtual"),
        "target": ("x_d", "r_d"),
    }
    for entity, (position, rotation) in poses.items():
        if entity in AXES_M:
            rec.log(f"{w}{entity}", rr.TransformAxes3D(axis_length=AXES_M[entity]), static=True)
        quaternion = Rotation.from_matrix(col[rotation]).as_quat()  # (n, 4) x y z w, as Rerun takes it
        rec.send_columns(
            f"{w}{entity}", times, rr.Transform3D.columns(translation=col[position], quaternion=quaternion)
        )
    if all(key(name) in data for name in ESTIMATE_COLUMNS):  # the estimate, at the samples that have one
        x_est = np.asarray(data[key("x_est")], dtype=np.float64)
        R_est = np.asarray(data[key("R_est")], dtype=np.float64)
        known = np.isfinite(x_est).all(axis=1) & np.isfinite(R_est).reshape(n, -1).all(axis=1)
        if known.any():
            rec.log(f"{w}estimated_frame", rr.TransformAxes3D(axis_length=AXES_M["estimated_frame"]), static=True)
            at = [rr.TimeColumn(TIMELINE, duration=np.round(t[known] * 1e9).astype("timedelta64[ns]"))]
            quaternion = Rotation.from_matrix(R_est[known]).as_quat()
            rec.send_columns(
                f"{w}estimated_frame", at, rr.Transform3D.columns(translation=x_est[known], quaternion=quaternion)
            )
    tip_colors = FINGER_COLORS.copy()
    tip_colors[:, 3] = 150  # see-through: the contact arrows and the frames inside show
    rec.log(
        f"{w}hand/tips",
        rr.Ellipsoids3D(
            half_sizes=np.repeat(geometry.tip_radii[:, None], 3, axis=1), colors=tip_colors, fill_mode="solid"
        ),
        static=True,
    )
    rec.send_columns(
        f"{w}hand/tips", times, rr.Ellipsoids3D.columns(centers=col["x0"].reshape(-1, 3)).partition(np.full(n, 3))
    )
    # Static radii and colours only: a static component hides every temporal value of it.
    rec.log(
        f"{w}hand/links",
        rr.LineStrips3D.from_fields(radii=geometry.link_radii, colors=[(140, 150, 175, 255)] * 9),
        static=True,
    )
    segments = geometry.link_segments(col["q"], col["x0"])
    rec.send_columns(
        f"{w}hand/links", times, rr.LineStrips3D.columns(strips=segments.reshape(-1, 2, 3)).partition(np.full(n, 9))
    )
    # The force each fingertip puts on the object: along -n_j, f_j long (as app/web/scene.py draws it).
    vectors = -col["contact_normal"] * (np.maximum(col["f"], 0.0) * FORCE_SCALE + 1e-5)[..., None]
    colors = np.broadcast_to(FINGER_COLORS, (n, 3, 4)).copy()
    colors[col["f"] <= 0.0] = DETACHED_COLOR
    arrows = rr.Arrows3D.columns(
        origins=col["contact_point"].reshape(-1, 3), vectors=vectors.reshape(-1, 3), colors=colors.reshape(-1, 4)
    )
    rec.send_columns(f"{w}contacts", times, arrows.partition(np.full(n, 3)))
    for name in names:
        values = np.asarray(data[key(name)], dtype=np.float64)
        for part, index in series_parts(name, values.shape[1:], geometry.kinematics.joint_names):
            rec.send_columns(
                f"plots/{prefix}{name}/{part}", times, rr.Scalars.columns(scalars=values[(slice(None), *index)])
            )


def blueprint(rrb, look_at: np.ndarray, names):
    """The 3-D scene beside the paper's plots: x_M and x_d, f_j, then one tab per other array."""
    eye = rrb.EyeControls3D(position=look_at + EYE_OFFSET, look_target=look_at, eye_up=(0.0, 0.0, 1.0))
    first = [
        rrb.TimeSeriesView(name="x_M and x_d [m]", origin="plots", contents=["plots/x_m/**", "plots/x_d/**"]),
        rrb.TimeSeriesView(name="f_j [N]", origin="plots/f"),
    ]
    rest = [rrb.TimeSeriesView(name=name, origin=f"plots/{name}") for name in names if name not in ("x_m", "x_d", "f")]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="hand and object", origin="world", eye_controls=eye),
            rrb.Vertical(*first, rrb.Tabs(*rest), row_shares=[1, 1, 1]),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def write_rrd(
    path: Path, data: dict[str, np.ndarray], models=("mujoco",), mjcf: Path | str = HAND_XML, name: str = "blindgrasp"
) -> Path:
    """The recorded samples in `data` (the primary model's columns by name, a second model's as
    "<model>_<name>") as a .rrd at `path`, written whole or not at all."""
    from blindgrasp.sim.run import TRAJECTORY

    rr = require_rerun()
    import rerun.blueprint as rrb

    missing = [k for k in SCENE_COLUMNS if k not in data]
    if missing:
        raise ValueError(f"a Rerun recording needs the recorded columns {', '.join(missing)} (sim/run.py DRAWN)")
    if len(data["t"]) < 1:
        raise ValueError("a Rerun recording needs at least one sample")
    geometry = Geometry(mjcf)
    names = [k for k in TRAJECTORY if k != "t"]

    def write(tmp: Path) -> None:
        rec = rr.RecordingStream("blindgrasp", recording_id=uuid.uuid4(), send_properties=True)
        look_at = np.asarray(data["x"][0], dtype=np.float64)
        rec.save(str(tmp), default_blueprint=blueprint(rrb, look_at, names))
        rec.send_recording_name(name)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for k, model in enumerate(models):
            prefix = "" if k == 0 else f"{model}_"
            log_model(
                rr,
                rec,
                data,
                lambda n, p=prefix: p + n if n != "t" else "t",
                geometry,
                "" if k == 0 else f"{model}/",
                names,
            )
        rec.flush()
        rec.disconnect()  # closes the file: its footer is written

    return write_atomic(Path(path), write)
