"""`blindgrasp limits`: the bisection's logic on a known boundary, and the real command on a short
scenario, its limits checked by fresh runs on either side."""

from __future__ import annotations

import json

import numpy as np
import pytest

from blindgrasp.app.cli import main
from blindgrasp.sim.backends import make_backend
from blindgrasp.sim.run import run_scenario
from blindgrasp.sim.scenario import load_scenario_table, parse_scenario
from blindgrasp.sim.study.limits import DIRECTIONS, KINDS, find_limits, tapped_table
from blindgrasp.sim.study.pool import Outcome
from tests.conftest import RAY_GROUP


class KnownBoundary:
    """An engine whose runs recover below a known size per direction (and, for -z, also fail in
    a band below the limit, which the check below the limit must find)."""

    def __init__(self, limit):
        self.limit, self.calls = limit, 0

    def run(self, tasks):
        for t in tasks:
            self.calls += 1
            d = t.data["disturbance"][0]
            kind = "force" if "force" in d else "torque"
            vector = np.array(d[kind])
            size = float(np.abs(vector).max())
            direction = ("+" if vector.sum() >= 0 else "-") + "xyz"[int(np.abs(vector).argmax())]
            ok = size <= self.limit(kind, direction) and not (
                kind == "force" and direction == "-z" and 1.2 < size < 1.3
            )
            summary = {"recovered": ok, "tip_through": False, "dropped": False, "detached": not ok}
            yield Outcome(t.key, "ok", summary, "")


def test_the_bisection_finds_a_known_boundary_within_its_tolerance():
    limit = {
        "force": dict(zip(DIRECTIONS, (1.0, 2.0, 3.0, 4.0, 12.0, 5.0), strict=True)),
        "torque": dict(zip(DIRECTIONS, (0.01, 0.02, 0.03, 0.04, 0.05, 0.06), strict=True)),
    }
    engine = KnownBoundary(lambda kind, d: limit[kind][d])
    doc = find_limits("hold", "mujoco", engine, at=0.1, settle=0.4)
    for kind, (key, hi, tol) in KINDS.items():
        for d in DIRECTIONS:
            found, fails = doc[key][d], doc[f"{kind}_fails_at"][d]
            if limit[kind][d] >= hi:  # beyond the search: reported as the search's end, never failed
                assert found == hi and fails is None and doc[f"{kind}_failure"][d] is None
            else:
                assert found <= limit[kind][d] < fails and fails - found <= tol
                assert doc[f"{kind}_failure"][d] == "detached"
    assert doc["force_monotonic"] == {d: d != "-z" for d in DIRECTIONS}  # the band below -z's limit is found
    assert all(doc["torque_monotonic"].values())
    assert doc["runs"] == engine.calls


def test_the_tapped_scenario_keeps_the_grasp_up_to_the_tap():
    base, src = load_scenario_table("paper-steps")
    s = parse_scenario(tapped_table(base, "torque", "-y", 0.02, at=2.0, settle=1.0), src)
    assert [sp.t for sp in s.setpoints] == [0.0, 1.0]  # the rotation step at 4 s is left out
    assert s.duration == pytest.approx(3.05)
    (d,) = s.disturbances
    assert d.t == 2.0 and d.duration == 0.05 and list(d.torque) == [0.0, -0.02, 0.0] and not d.force.any()


@RAY_GROUP
def test_limits_on_a_short_scenario_and_on_a_ray_cluster(tmp_path, ray_cluster):
    """The real command on two workers: every direction's limit in its range, each limit's two
    sides run again on a fresh backend; the same command on a Ray cluster finds the same limits.
    (Two tests once: the second searched the same limits again, on one worker, to compare.)"""
    assert (
        main(
            [
                "limits",
                "--scenario",
                "hold",
                "--backend",
                "mujoco",
                "--at",
                "0.1",
                "--settle",
                "0.4",
                "--workers",
                "2",
                "--out",
                str(tmp_path / "here"),
            ]
        )
        == 0
    )
    doc = json.loads((tmp_path / "here" / "limits.json").read_text())
    assert (tmp_path / "here" / "limits.png").read_bytes()[:4] == b"\x89PNG"
    assert doc["scenario"] == "hold" and doc["backend"] == "mujoco" and doc["tap_s"] == 0.05
    for kind, (key, hi, tol) in KINDS.items():
        assert set(doc[key]) == set(DIRECTIONS)
        for d in DIRECTIONS:  # every direction has a limit well above the app's own taps and below the search end
            assert (0.3 if kind == "force" else 0.003) < doc[key][d] < hi
            assert doc[f"{kind}_fails_at"][d] - doc[key][d] <= tol
            assert doc[f"{kind}_failure"][d] in ("tip_through", "dropped", "detached", "strayed")
    # The limit's two sides, run again on a fresh backend (not the study's warm one).
    base, src = load_scenario_table("hold")
    for kind, d in (("force", "+y"), ("torque", "-z")):
        key = KINDS[kind][0]
        sides = {
            size: run_scenario(
                parse_scenario(tapped_table(base, kind, d, size, 0.1, 0.4), src), make_backend("mujoco")
            ).summary["recovered"]
            for size in (doc[key][d], doc[f"{kind}_fails_at"][d])
        }
        assert list(sides.values()) == [True, False], (kind, d, sides)
    args = ["limits", "--scenario", "hold", "--backend", "mujoco", "--at", "0.1", "--settle", "0.4"]
    assert main([*args, "--ray", ray_cluster, "--out", str(tmp_path / "ray")]) == 0
    assert json.loads((tmp_path / "ray" / "limits.json").read_text()) == doc


def test_limits_rejects_a_bad_scenario_and_range(tmp_path, capsys):
    assert main(["limits", "--scenario", "no-such", "--out", str(tmp_path)]) == 2
    assert "no such scenario file" in capsys.readouterr().err
    assert main(["limits", "--settle", "0", "--out", str(tmp_path)]) == 2
    assert not (tmp_path / "limits.json").exists()
