"""The web app with a read-out of your own: the sum of the three grasp forces, on every page.

python examples/custom_readout.py            # open the printed address; Ctrl+C stops
python examples/custom_readout.py --seconds 5
"""

import argparse
import threading

import blindgrasp

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seconds", type=float, help="stop after this many seconds (default: at Ctrl+C)")
parser.add_argument("--port", type=int, help="a free port in [0, 65535] (default 8080 or the next free one)")
args = parser.parse_args()

state = {"views": 0, "readout": None}
first_frame = threading.Event()


def readout(view) -> None:
    """Called on the simulation thread for each published frame (50 per second): keep it short."""
    state["views"] += 1
    total = float(view.snapshot.f.sum())  # f_1 + f_2 + f_3 [N], the fingertips' normal forces (9)
    if state["readout"] is not None and state["views"] % 10 == 0:  # five updates a second is plenty
        state["readout"].content = f"**sum of f_j** = {total:.3f} N at t = {view.t:.2f} s"
    state["last"] = (view.t, total)
    first_frame.set()


app = blindgrasp.start_app("paper-steps", "mujoco", port=args.port, on_view=readout)
state["readout"] = app.server.gui.add_markdown("**sum of f_j**: waiting for the first frame")
print(f"open {app.url}", flush=True)
first_frame.wait(timeout=300)  # the first run on a machine compiles the physics first (about 30 s)
blindgrasp.serve_for(app, args.seconds)
t, total = state.get("last", (0.0, float("nan")))
print(f"{state['views']} views; last: t = {t:.2f} s, sum of f_j = {total:.3f} N")
