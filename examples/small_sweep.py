"""A small sweep written from Python and read back with the csv module: the grasp force f_d
against the drift of the true object from the virtual frame.

    python examples/small_sweep.py --out runs/f_d --duration 2
"""

import argparse
import csv
from pathlib import Path

import blindgrasp

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--out", default="runs/f_d", help="the sweep's folder (run again: it resumes)")
parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per point (default 2)")
parser.add_argument("--workers", type=int, default=1, help="processes, in [1, 1024] (default 1)")
args = parser.parse_args()

out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
spec = out / "f_d.toml"  # the format is at the top of sim/study/sweep.py
spec.write_text(
    f'scenario = "paper-steps"\nbackends = ["mujoco"]\nduration = {args.duration!r}\n[grid]\n"gains.f_d" = [0.5, 1.0]\n'
)
blindgrasp.sweep(spec, out, workers=args.workers, figures=False, read_rows=False)

with open(out / "results.csv", newline="") as f:  # what any other tool reads
    for row in csv.DictReader(f):
        drift_mm = float(row["mismatch_position_m"]) * 1e3
        print(
            f"{row['id']}: f_d = {row['gains.f_d']} N -> |x - x_M| = {drift_mm:.2f} mm, "
            f"min force {float(row['min_grasp_force_N']):.3f} N ({row['status']})"
        )
