"""Rerun recordings (.rrd): `blindgrasp run --rrd` and the app's download, read back through
rerun-sdk's own reader (rerun.chunk.RrdReader); without the extra, exit status 2 and nothing written."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from blindgrasp.app.tools.viser_client import ViserTestClient, wait_until
from blindgrasp.sim.run import TRAJECTORY

pytest.importorskip("rerun", reason="the optional extra blindgrasp[rerun] (make test installs it)")
from rerun.chunk import RrdReader  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENE = (
    "world/object",
    "world/object_frame",
    "world/virtual_frame",
    "world/target",
    "world/hand/tips",
    "world/hand/links",
    "world/contacts",
)


def read_rrd(path: Path) -> dict[str, dict]:
    """entity path -> {"static": [record batches], "sim_time": ns (n,), column name -> values (n, ...)}."""
    entities: dict[str, dict] = {}
    for chunk in RrdReader(path).stream():
        entry = entities.setdefault(chunk.entity_path.lstrip("/"), {"static": [], "rows": []})
        batch = chunk.to_record_batch()
        if chunk.is_static:
            entry["static"].append(batch)
        else:
            assert chunk.timeline_names == ["sim_time"], (chunk.entity_path, chunk.timeline_names)
            entry["rows"].append(batch)
    for entry in entities.values():
        batches = entry.pop("rows")
        if batches:
            time = np.concatenate([b.column("sim_time").cast(pa.int64()).to_numpy() for b in batches])
            order = np.argsort(time, kind="stable")
            entry["sim_time"] = time[order]
            for name in batches[0].schema.names:
                if ":" in name:
                    values = [v for b in batches for v in b.column(name).to_pylist()]
                    entry[name] = [values[i] for i in order]
    return entities


def test_run_rrd_loads_back_with_the_scene_and_every_series(tmp_path):
    """`run --rrd`: the scene's entities and a scalar per element of every trajectory.npz array,
    one row per sample on sim_time, the values those of trajectory.npz, the geometry the model's."""
    import mujoco

    from blindgrasp.app.cli import main
    from blindgrasp.control.kinematics import TIP_GEOMS
    from blindgrasp.control.paths import HAND_XML
    from blindgrasp.sim.output.rerun import FORCE_SCALE

    out, rrd = tmp_path / "run", tmp_path / "run.rrd"
    assert (
        main(
            [
                "run",
                "--scenario",
                "paper-steps",
                "--duration",
                "0.3",
                "--out",
                str(out),
                "--no-figures",
                "--rrd",
                str(rrd),
            ]
        )
        == 0
    )
    npz = np.load(out / "trajectory.npz")
    t_ns = np.round(npz["t"] * 1e9).astype(np.int64)
    entities = read_rrd(rrd)
    for path in SCENE:
        np.testing.assert_array_equal(entities[path]["sim_time"], t_ns, err_msg=path)  # one row per sample
    plotted = {p for p in entities if p.startswith("plots/")}
    assert len(plotted) == sum(int(np.prod(npz[k].shape[1:])) for k in TRAJECTORY if k != "t")
    for name in TRAJECTORY[1:]:
        assert any(p.startswith(f"plots/{name}/") for p in plotted), name
    for path, expected in {
        "plots/x_m/x": npz["x_m"][:, 0],
        "plots/R/01": npz["R"][:, 0, 1],
        "plots/q/thumb_j3": npz["q"][:, 10],
        "plots/f/middle": npz["f"][:, 1],
        "plots/push/fz": npz["push"][:, 2],
    }.items():
        np.testing.assert_array_equal(entities[path]["sim_time"], t_ns, err_msg=path)
        np.testing.assert_allclose(np.ravel(entities[path]["Scalars:scalars"]), expected, err_msg=path)
    last = -1
    np.testing.assert_allclose(
        entities["world/virtual_frame"]["Transform3D:translation"][last][0], npz["x_m"][last], atol=1e-7
    )
    known = np.isfinite(npz["x_est"]).all(axis=1)  # the estimated frame where the observer ran
    assert known.sum() > 10
    np.testing.assert_array_equal(entities["world/estimated_frame"]["sim_time"], t_ns[known])
    np.testing.assert_allclose(
        entities["world/estimated_frame"]["Transform3D:translation"][last][0], npz["x_est"][last], atol=1e-7
    )
    forces = np.linalg.norm(entities["world/contacts"]["Arrows3D:vectors"][last], axis=1)
    np.testing.assert_allclose(forces, np.maximum(npz["f"][last], 0) * FORCE_SCALE + 1e-5, rtol=1e-5)
    m = mujoco.MjModel.from_xml_path(str(HAND_XML))
    half = entities["world/object"]["static"][0].column("Boxes3D:half_sizes").to_pylist()[0][0]
    np.testing.assert_allclose(half, m.geom("object_geom").size, rtol=1e-6)
    radii = entities["world/hand/tips"]["static"][0].column("Ellipsoids3D:half_sizes").to_pylist()[0]
    np.testing.assert_allclose(np.array(radii)[:, 0], [m.geom(g).size[0] for g in TIP_GEOMS], rtol=1e-6)
    assert not list(tmp_path.glob(".*.part"))


def test_rrd_without_the_extra_exits_2_and_writes_nothing(tmp_path):
    """rerun blocked from importing (as if not installed): exit status 2, the install hint, and
    neither the output folder nor the .rrd made (checked before the simulation)."""
    out, rrd = tmp_path / "run", tmp_path / "out.rrd"
    argv = ["run", "--duration", "0.05", "--out", str(out), "--rrd", str(rrd)]
    block = "import sys; sys.modules['rerun'] = None"  # `import rerun` now raises ImportError
    code = f"{block}; from blindgrasp.app.cli import main; raise SystemExit(main({argv!r}))"
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.returncode == 2, proc.stderr
    assert "pip install 'blindgrasp[rerun]'" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr  # one clear line
    assert list(tmp_path.iterdir()) == []


def test_an_rrd_that_fails_midway_leaves_no_file(tmp_path, monkeypatch):
    from blindgrasp.sim.output import rerun as rrd_module
    from blindgrasp.sim.recording import snapshot_columns
    from blindgrasp.sim.run import DRAWN, RECORDED

    n = 5
    data = {name: np.zeros((n, *shape)) for name, (shape, _) in snapshot_columns(RECORDED + DRAWN, float).items()}
    data["t"] = np.arange(n) * 1e-3
    data["R"] = data["r_virtual"] = data["r_d"] = np.broadcast_to(np.eye(3), (n, 3, 3))

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(rrd_module, "log_model", broken)
    with pytest.raises(OSError, match="disk full"):
        rrd_module.write_rrd(tmp_path / "x.rrd", data)
    assert list(tmp_path.iterdir()) == []


def test_the_app_downloads_an_rrd_and_says_how_to_get_the_extra(app, tmp_path, monkeypatch):
    """Download Rerun recording (.rrd): the recorded window, every sample on sim_time; with the
    extra missing on the server, the viewer is told how to install it and nothing is built."""
    from blindgrasp.app.web.panel import downloads

    loop = app.loop
    assert wait_until(lambda: len(loop.view.recording) > 20)
    client = ViserTestClient(app.server.get_port())
    try:
        button = client.gui_uuid("Download Rerun recording (.rrd)")
        monkeypatch.setattr(downloads, "rerun_available", lambda: False)
        client.click(button)
        assert client.wait_for(lambda: any("pip install 'blindgrasp[rerun]'" in n for n in client.notifications()))
        assert app.exporter.completed == 0
        monkeypatch.undo()
        client.click(button)

        start, got = client.wait_for_download(timeout=120)
        assert start is not None and len(got) >= start["part_count"], "the download never completed"
        assert start["filename"] == "blindgrasp_recording.rrd"
        path = tmp_path / start["filename"]
        path.write_bytes(b"".join(bytes(m["content"]) for m in sorted(got, key=lambda m: m["part_index"])))
    finally:
        client.close()
    entities = read_rrd(path)
    rows = len(entities["plots/x_m/x"]["sim_time"])
    assert rows > 20
    for name in SCENE:
        assert len(entities[name]["sim_time"]) == rows, name
    assert len(entities["world/estimated_frame"]["sim_time"]) > 10  # the page's download draws the estimate too
