"""The recording shared by the run, the app's plots and export, and the history."""

import threading

import numpy as np
import pytest

from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.recording import SNAPSHOT_COLUMNS, Recording, snapshot_columns


def _rows(n, start=0):
    return [{"t": float(k), "q": np.full(13, k, dtype=float), "s": np.arange(3) + k} for k in range(start, start + n)]


def _recording(cap=None, chunk=10):
    return Recording({"t": ((), np.float64), "q": ((13,), np.float32), "s": ((3,), np.float64)}, cap=cap, chunk=chunk)


def test_columns_of_several_dtypes_round_trip():
    rec = _recording()
    for row in _rows(25):
        rec.add(row)
    assert len(rec) == 25 and rec.count == 25
    data = rec.data()
    np.testing.assert_array_equal(data["t"], np.arange(25.0))
    assert data["q"].dtype == np.float32 and data["q"].shape == (25, 13) and data["s"].dtype == np.float64
    np.testing.assert_array_equal(data["s"][7], [7, 8, 9])
    np.testing.assert_array_equal(rec.data(-3)["t"], [22, 23, 24])
    np.testing.assert_array_equal(rec.data(9, 12)["t"], [9, 10, 11])  # across a chunk boundary
    assert rec.row(-1)["t"] == 24.0 and rec.search("t", 12.5) == 12 and rec.search("t", -1.0) == 0


def test_cap_drops_the_oldest_chunk_and_says_so():
    rec = _recording(cap=20)
    for row in _rows(45):
        rec.add(row)
    assert rec.full and rec.dropped >= 10 and 20 <= len(rec) <= 30
    t = rec.data()["t"]
    assert t[-1] == 44 and np.all(np.diff(t) == 1) and t[0] == rec.dropped


@pytest.mark.parametrize("keep", [0, 7, 10, 20, 23])
def test_truncate_discards_later_rows(keep):
    rec = _recording()
    for row in _rows(23):
        rec.add(row)
    rec.truncate(keep)
    assert len(rec) == keep
    for row in _rows(5, start=100):
        rec.add(row)
    np.testing.assert_array_equal(rec.data()["t"], [*range(keep), *range(100, 105)])


def test_a_snapshot_round_trips():
    snap = MujocoBackend().snapshot()
    rec = Recording(snapshot_columns(SNAPSHOT_COLUMNS, np.float64))
    rec.add_snapshot(snap)
    row = rec.row(0)
    np.testing.assert_array_equal(row["tip_forces"], snap.tip_forces)
    np.testing.assert_array_equal(row["R"], snap.R)
    assert np.isnan(row["constraint_residual"])  # MuJoCo has no rolling constraint
    assert rec.first is snap


def test_reads_while_another_thread_writes():
    rec = _recording(chunk=50)
    stop = threading.Event()

    def writer():
        k = 0
        while not stop.is_set():
            rec.add({"t": float(k), "q": np.zeros(13), "s": np.zeros(3)})
            k += 1

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        for _ in range(200):
            t = rec.data()["t"]
            assert np.all(np.diff(t) == 1)  # never a torn or half-written row
    finally:
        stop.set()
        thread.join()


def test_the_mismatch_angle_of_stacks():
    """One sample, a stack against one reference, and a stack against a stack of references."""
    from blindgrasp.control.rotations import rotation_about
    from blindgrasp.sim.mismatch import mismatch_angle_deg

    turns = np.array([rotation_about((0, 0, 1), d) for d in (0.0, 10.0, 20.0)])
    refs = np.array([rotation_about((1, 0, 0), d) for d in (5.0, 5.0, 5.0)])
    eye = np.eye(3)
    assert mismatch_angle_deg(turns[1], eye, eye, eye) == pytest.approx(10.0)
    np.testing.assert_allclose(mismatch_angle_deg(turns, eye, np.tile(eye, (3, 1, 1)), eye), [0.0, 10.0, 20.0])
    np.testing.assert_allclose(mismatch_angle_deg(turns, turns, refs, refs), 0.0, atol=1e-6)
    np.testing.assert_allclose(mismatch_angle_deg(refs @ turns, refs, eye, eye), [0.0, 10.0, 20.0], atol=1e-9)


def test_the_history_records_a_sample_row_as_its_snapshot():
    """The history writes each model's snapshot columns from its flat sample row in one slice
    (app/loop/history.py): the recorded row is the one the snapshot's arrays give, column for column,
    None as NaN, on both models (the paper model has a residual and multipliers, MuJoCo none),
    and a multiplier that is not finite makes them all NaN, as the snapshot's None does."""
    from blindgrasp.app.loop.history import History
    from blindgrasp.app.loop.lockstep import Lockstep
    from blindgrasp.app.loop.simloop import SimLoop
    from blindgrasp.sim.backends import make_models
    from blindgrasp.sim.backends.snapshot import ROW, snapshot_from_flat
    from blindgrasp.sim.scenario import load_scenario

    models = make_models("both")
    loop = SimLoop(models, load_scenario("paper-steps"), running=False)
    lock = Lockstep(models)
    lock.advance(10)
    rows = lock.rows()
    bad = dict(rows, paper=rows["paper"].copy())
    bad["paper"][ROW["multipliers"].start] = np.inf
    for given in (rows, bad):
        live = {name: snapshot_from_flat(row) for name, row in given.items()}
        states = {name: b.get_state() for name, b in models.items()}
        fast, slow = History(models, cap=1000), History(models, cap=1000)
        fast.record(0.01, None, loop.settings, live, states, given)
        slow.record(0.01, None, loop.settings, live, states)
        a, b = fast.recording.row(0), slow.recording.row(0)
        assert a.keys() == b.keys()
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert live["paper"].multipliers is None and np.isnan(fast.recording.row(0)["paper:multipliers"]).all()
    assert np.isfinite(rows["paper"][ROW["multipliers"]]).all()  # the first pass had finite ones


def test_a_frozen_view_keeps_its_rows_whatever_the_recording_does():
    """Recording.frozen(): the rows held then, and exactly those, after more rows, a cap's drop,
    a branch's cut and rows written anew after it, and a reset (the app's views carry one: the
    drawing thread reads it while the simulation thread records on)."""
    rec = Recording({"t": ((), np.float64), "x": ((3,), np.float32)}, cap=20, chunk=10)
    for k in range(15):
        rec.add({"t": float(k), "x": np.full(3, k)})
    view = rec.frozen()
    expected = view.data()
    rec.truncate(12)  # a branch cuts inside the view's last chunk, and rows are written anew after the cut
    for _ in range(5):
        rec.add({"t": -1.0, "x": np.full(3, -1)})
    for k in range(20, 60):  # more rows: the cap drops the oldest chunks
        rec.add({"t": float(k), "x": np.full(3, k)})
    rec.clear()
    got = view.data()
    assert len(view) == 15 and view.count == 15 and not view.full
    for name in expected:
        np.testing.assert_array_equal(got[name], expected[name])
    assert view.search("t", 7.5) == 7 and view.row(-1)["t"] == 14.0


def test_search_finds_the_row_across_chunks_without_copying_every_column():
    """Recording.search is a binary search on one column: the same answers as np.searchsorted on
    the whole column, at chunk boundaries, before the first row and past the last."""
    rec = Recording({"t": ((), np.float64), "big": ((500,), np.float32)}, cap=40, chunk=10)
    for k in range(57):
        rec.add({"t": 0.01 * k, "big": np.zeros(500)})
    t = rec.data(names=("t",))["t"]
    for value in [-1.0, 0.0, 0.005, *t, *(t + 1e-9), *(t - 1e-9), 0.56, 99.0]:
        assert rec.search("t", value) == max(int(np.searchsorted(t, value, side="right")) - 1, 0), value


def test_add_rows_writes_what_add_block_writes_across_chunks():
    """A block of sample rows written as runs of slices (row_runs: the sample row's columns in the
    recording's order are one run) holds what add_block holds, also where a block spans chunks."""
    from blindgrasp.sim.backends.snapshot import ROW, ROW_WIDTH

    columns = snapshot_columns(tuple(ROW), np.float64)
    by_block, by_rows = Recording(columns, chunk=7), Recording(columns, chunk=7)
    runs = by_rows.row_runs(ROW)
    assert len(runs) < len(by_rows.where)  # columns merged
    rows = np.random.default_rng(3).normal(size=(17, ROW_WIDTH))
    for part in (rows[:5], rows[5:]):  # 5, then 12 rows: across two chunk boundaries
        by_block.add_block({name: part[:, ROW[name]] for name in ROW})
        by_rows.add_rows(part, runs)
    a, b = by_block.data(), by_rows.data()
    assert by_rows.count == 17 and a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(b[name], a[name], err_msg=name)
