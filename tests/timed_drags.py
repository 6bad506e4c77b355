"""Issue 35 item 4, measured: N gizmo drags at a browser's 60 Hz, on both models, with K busy
processes beside the app; a drag is lost when the target it ends with is not the last pose its
viewer let go of (clamped to the reachable workspace as every live pose is).

    python tests/timed_drags.py [--drags 40] [--hogs 2]

Each drag has 12 poses 1/60 s apart along a random path, a third of them beyond the 15 mm / 30 deg
clamp mid-way, and ends at a random pose (inside or beyond it). One line: drags, lost, and the
worst distance between the target and the expected pose. Exit status 0 when none is lost.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.stress import _spin  # noqa: E402

HZ = 60.0
POSES = 12


def main(argv: list[str] | None = None) -> int:
    from blindgrasp.app.tools.viser_client import ViserTestClient
    from blindgrasp.app.web.server import build_app
    from blindgrasp.control.gains import Targets, clamp_targets
    from blindgrasp.control.rotations import matrix_to_quat, rotation_from_vector_deg
    from blindgrasp.sim.backends import make_models
    from blindgrasp.sim.scenario import load_scenario
    from tests.conftest import roundtrip

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--drags", type=int, default=40)
    parser.add_argument("--hogs", type=int, default=2)
    args = parser.parse_args(argv)
    stop = multiprocessing.Event()
    hogs = [multiprocessing.Process(target=_spin, args=(stop,), daemon=True) for _ in range(args.hogs)]
    for h in hogs:
        h.start()
    app = build_app(make_models("both"), load_scenario("hold"), port=0)
    app.loop.start()
    viewer = ViserTestClient(app.server.get_port())
    rng = np.random.default_rng(35)
    lost, worst = 0, 0.0
    try:
        grasp = app.loop.view.grasp_frame
        x_m0, r0 = grasp
        owner = viewer.owner("/target")
        # The rings as drawn (sensitivity 1): the target is the pose let go of (app/web/scene.py scaled_turn).
        viewer.send("GuiUpdateMessage", uuid=viewer.gui_uuid("Ring sensitivity"), updates={"value": 1.0})
        roundtrip(app, viewer)
        for _ in range(args.drags):
            viewer.send("TransformControlsDragStartMessage", name="/target", owner=owner)
            for k in range(POSES):
                far = k == POSES // 2 and rng.random() < 1 / 3  # mid-way beyond the clamp
                offset = rng.normal(size=3) * (0.012 if far else 0.004) + (0.02 if far else 0.0)
                turn = rng.normal(size=3) * (25.0 if far else 4.0)
                q = rotation_from_vector_deg(turn)  # the gizmo's attitude is R~_d R~(0)^T (app/web/scene.py)
                r_d = q @ r0
                viewer.send(
                    "TransformControlsUpdateMessage",
                    name="/target",
                    wxyz=[float(v) for v in matrix_to_quat(q)],
                    position=[float(v) for v in x_m0 + offset],
                    owner=owner,
                )
                time.sleep(1.0 / HZ)  # a browser's pace: the drag's timing is what is measured
            viewer.send("TransformControlsDragEndMessage", name="/target", owner=owner)
            expected, _ = clamp_targets(Targets(x_m0 + offset, r_d), grasp)
            got = roundtrip(app, viewer).settings.targets
            miss = float(np.abs(got.x_d - expected.x_d).max() + np.abs(got.r_d - expected.r_d).max())
            worst = max(worst, miss)
            lost += miss > 1e-9
    finally:
        viewer.close()
        app.stop()
        stop.set()
        for h in hogs:
            h.join(5)
    where = f"{args.drags} drags at {HZ:.0f} Hz, both models, {args.hogs} busy processes"
    print(f"{where}: {lost} lost (worst {worst:.1e})")
    return 0 if lost == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
