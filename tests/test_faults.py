"""Faults: hostile websocket messages, a stalled viewer, bad GUI numbers, the watchdog, the host."""

import dataclasses

import msgspec
import numpy as np
import pytest

from blindgrasp.app.tools.viser_client import ViserTestClient
from blindgrasp.app.web.server import build_app, host_warning
from blindgrasp.sim.backends.checks import SimulationDiverged, Watchdog
from blindgrasp.sim.backends.mujoco import MujocoBackend
from tests.conftest import roundtrip, wait_until


def test_hostile_messages_stop_neither_the_simulation_nor_other_clients(app):
    port = app.server.get_port()
    bystander = ViserTestClient(port)
    attacker = ViserTestClient(port)
    x_d_before = app.loop.view.settings.targets.x_d.copy()
    f_d_field = attacker.gui_uuid("f_d [N]")  # its own panel, before it gets itself thrown out
    rng = np.random.default_rng(1)
    attacker.send_raw(rng.bytes(64))  # random bytes
    for payload in (
        {"type": "NoSuchMessage"},
        {"type": "TransformControlsUpdateMessage", "name": "/target", "wxyz": "abc", "position": 3, "owner": ""},
        {
            "type": "TransformControlsUpdateMessage",
            "name": "/target",
            "wxyz": [1, 0, 0, 0],
            "position": [0.0] * 1_000_000,
            "owner": "",
        },
        {"type": "GuiUpdateMessage", "uuid": f_d_field, "updates": {"value": "lots"}},
        {"type": "GuiUpdateMessage", "uuid": "nope", "updates": {"value": 1}},
    ):
        try:
            attacker.send_raw(msgspec.msgpack.encode(payload))
        except Exception:
            break  # viser may close the attacker's connection: that is allowed
    fresh = ViserTestClient(port)  # a NaN pose from a well-formed client
    fresh.drag_target([float("nan"), float("inf"), 0.0], wxyz=(float("nan"), 0.0, 0.0, 0.0))
    t0 = app.loop.view.t
    assert wait_until(lambda: app.loop.view.t > t0 + 0.5), "the simulation thread stopped"
    assert app.loop.view.status.level != "error"
    assert np.all(np.isfinite(app.loop.view.settings.targets.x_d))
    np.testing.assert_allclose(app.loop.view.settings.targets.x_d, x_d_before)
    n = len(bystander.positions("/virtual_frame"))
    assert wait_until(lambda: len(bystander.positions("/virtual_frame")) > n + 10), "the other client got no updates"
    for c in (bystander, attacker, fresh):
        c.close()


def test_a_stalled_client_does_not_slow_the_simulation(app):
    stalled = ViserTestClient(app.server.get_port(), read=False)  # connects, then never reads
    other = ViserTestClient(app.server.get_port())
    try:
        assert wait_until(lambda: len(app.panels) == 2)  # the stalled viewer is in
        # The stalled socket blocks nothing: while it is connected the simulation goes on for a
        # simulated second and the other viewer gets 20 more scene updates (how soon is not the
        # point: the deadline only ends a test whose simulation or drawing is stuck).
        t0, n = app.loop.view.t, len(other.positions("/virtual_frame"))
        assert wait_until(lambda: app.loop.view.t > t0 + 1.0, timeout=60), "the simulation is stuck"
        assert wait_until(lambda: len(other.positions("/virtual_frame")) > n + 20, timeout=60), "drawing is stuck"
        assert len(app.panels) == 2  # the stalled viewer was there all along
    finally:
        stalled.close()
        other.close()


def test_bad_gui_numbers_are_refused(app):
    client = ViserTestClient(app.server.get_port())
    gains = app.loop.view.settings.gains
    client.send("GuiUpdateMessage", uuid=client.gui_uuid("f_d [N]"), updates={"value": -1.0})
    client.send("GuiUpdateMessage", uuid=client.gui_uuid("C_t [N m s/rad]"), updates={"value": "1, 2"})
    client.send("GuiUpdateMessage", uuid=client.gui_uuid("K_px (diag)"), updates={"value": [1e9, 0, 0]})
    # Each refusal is answered with a notification naming the gain and its range.
    assert wait_until(lambda: len(client.notifications()) >= 3), client.notifications()
    said = " ".join(client.notifications())
    assert "f_d" in said and "C_t: expected 5 numbers" in said and "K_px" in said and "[0, 10000]" in said
    panel = next(iter(app.panels.values()))
    fields = next(f for f in panel.folders if hasattr(f, "fields")).fields
    assert fields["f_d"].value == gains.f_d and fields["K_px"].value[0] == 250.0  # the fields revert
    assert roundtrip(app, client).settings.gains == gains  # nothing reached the simulation
    client.send("GuiUpdateMessage", uuid=client.gui_uuid("f_d [N]"), updates={"value": 1.5})
    assert wait_until(lambda: app.loop.view.settings.gains.f_d == 1.5)
    client.close()


def test_watchdog_catches_energy_growth_nan_and_residual():
    snap = MujocoBackend().snapshot()
    dog = Watchdog()
    dog.check(snap)
    dog.check(dataclasses.replace(snap, energy=snap.energy * 2))  # a transient is fine
    with pytest.raises(SimulationDiverged, match="energy grows without bound"):
        dog.check(dataclasses.replace(snap, energy=snap.energy * 50 + 1.0))
    with pytest.raises(SimulationDiverged, match="non-finite"):
        Watchdog().check(dataclasses.replace(snap, qd=np.full(13, np.nan)))
    with pytest.raises(SimulationDiverged, match="constraint residual"):
        Watchdog().check(dataclasses.replace(snap, constraint_residual=1e-3))
    dog.rebase()
    dog.check(dataclasses.replace(snap, energy=snap.energy * 50 + 1.0))  # a new target: a new reference


def test_runaway_run_is_reported_by_the_cli(tmp_path, capsys):
    """A crushing squeeze and a stiff attitude loop turned 60 deg: the run diverges, exit 3, data kept."""
    from blindgrasp.app.cli import main

    path = tmp_path / "wild.toml"
    path.write_text(
        'name = "wild"\nduration = 2.0\n[gains]\nf_d = 20.0\nK_X = 1000.0\nK_Y = 1000.0\n'
        "[[setpoint]]\nt = 0.0\n[[setpoint]]\nt = 0.1\n"
        "rotation_axis = [1, 0, 0]\nrotation_deg = 60\n"
    )
    assert main(["run", "--scenario", str(path), "--out", str(tmp_path / "out"), "--no-figures"]) == 3
    assert "diverged" in capsys.readouterr().err
    assert (tmp_path / "out" / "trajectory.npz").exists()


def test_host_warning():
    from blindgrasp.app.web.access import Access

    assert host_warning("127.0.0.1") is None and host_warning("localhost") is None
    warning = host_warning("0.0.0.0", Access("0.0.0.0", open_access=True))
    assert warning and "no authentication" in warning
    access = Access("0.0.0.0", presenter_key="lecture42")
    assert "only a presenter steers" in host_warning("0.0.0.0", access) and "lecture42" in host_warning(
        "0.0.0.0", access
    )


def test_without_explicit_port_the_url_is_the_real_one():
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        taken = sock.getsockname()[1]
        application = build_app(MujocoBackend(), None, port=taken, explicit_port=False)
        try:
            assert application.server.get_port() != taken
            assert application.url == f"http://127.0.0.1:{application.server.get_port()}"
        finally:
            application.stop()


def test_the_drop_monitor_reads_a_block_of_rows_as_row_by_row():
    """DropMonitor.update_rows (a block, with its shortcut when every row is held) says the same as
    update() on each row's snapshot: where the drop is, its sentence, and what it remembers across
    blocks (a loose spell that starts in one block and ends the next)."""
    from blindgrasp.sim.backends.checks import SETTLE_S, DropMonitor
    from blindgrasp.sim.backends.snapshot import ROW, ROW_WIDTH, snapshot_from_flat

    rng = np.random.default_rng(3)
    drops = 0
    for trial in range(40):
        n = 400
        rows = np.zeros((n, ROW_WIDTH))
        rows[:, ROW["t"].start] = SETTLE_S - 0.05 + 1e-3 * np.arange(n)
        loose = np.zeros(n, dtype=bool)
        for _ in range(rng.integers(0, 4)):  # a few loose spells, some longer than LOST_S
            start = rng.integers(0, n)
            loose[start : start + rng.integers(1, 90)] = True
        rows[:, ROW["in_contact"]] = np.where(loose[:, None], 0.0, 1.0)
        rows[:, ROW["f"]] = np.where(loose[:, None], 0.0, 0.4)
        one, block = DropMonitor(), DropMonitor()
        expected = next(((k, e) for k in range(n) if (e := one.update(snapshot_from_flat(rows[k])))), (n, None))
        got, start = (n, None), 0
        while start < n:
            size = int(rng.integers(1, 60))
            at, event = block.update_rows(rows[start : start + size])
            if event:
                got = (start + at, event)
                break
            start += size
        assert got == expected, trial
        drops += expected[1] is not None
    assert 5 < drops < 35  # both kinds of trial were drawn
    # A loose spell that ends a block, a block held throughout, then another short spell: two
    # spells of 30 ms, no drop (the held block ends the first, as row by row it would).
    t = SETTLE_S + 1e-3 * np.arange(120)
    rows = np.zeros((120, ROW_WIDTH))
    rows[:, ROW["t"].start] = t
    loose = ((t >= t[10]) & (t < t[40])) | (t >= t[90])
    rows[:, ROW["in_contact"]] = np.where(loose[:, None], 0.0, 1.0)
    rows[:, ROW["f"]] = np.where(loose[:, None], 0.0, 0.4)
    monitor = DropMonitor()
    assert [monitor.update_rows(rows[a:b])[1] for a, b in ((0, 40), (40, 90), (90, 120))] == [None] * 3
