"""A run of the paper's scenario, plotted: the true object drifts from the virtual frame.

python examples/plot_run.py --duration 6 --out mismatch.png
"""

import argparse

from matplotlib.figure import Figure  # the object API: no display, no pyplot state

import blindgrasp
from blindgrasp.sim.mismatch import mismatch_angle_deg, mismatch_position

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--scenario", default="paper-steps", help="a packaged scenario's name or a .toml path")
parser.add_argument("--duration", type=float, default=6.0, help="simulated seconds, in [0.001, 600] (default 6)")
parser.add_argument("--out", default="mismatch.png", help="the PNG to write (default mismatch.png)")
args = parser.parse_args()

result = blindgrasp.run(args.scenario, "mujoco", duration=args.duration)  # nothing written to disk
d = result.data  # the arrays of trajectory.npz, by name (t, q, x, R, x_m, r_virtual, x_d, f, ...)
t = d["t"]
error_mm = mismatch_position(d["x_m"], d["x_d"]) * 1e3  # what the controller sees and corrects
drift_mm = mismatch_position(d["x"], d["x_m"]) * 1e3  # the true object centre against the virtual one
angle = mismatch_angle_deg(d["R"], d["R"][0], d["r_virtual"], d["r_virtual"][0])  # turned since the grasp

fig = Figure(figsize=(7, 5), layout="constrained")
top, bottom = fig.subplots(2, 1, sharex=True)
top.plot(t, error_mm, label="|x_M - x_d| (the controller's error)")
top.plot(t, drift_mm, label="|x - x_M| (the true object vs the virtual frame)")
top.set(ylabel="[mm]", title=f"{result.scenario.name} on {result.backend}")
top.legend()
bottom.plot(t, angle, color="C3")
bottom.set(xlabel="t [s]", ylabel="true-vs-virtual angle [deg]")
fig.savefig(args.out, dpi=100)
s = result.summary
print(
    f"wrote {args.out}: {len(t)} samples, final |x - x_M| = {s['mismatch_position_m'] * 1e3:.2f} mm, "
    f"true-vs-virtual angle {s['mismatch_angle_deg']:.2f} deg"
)
