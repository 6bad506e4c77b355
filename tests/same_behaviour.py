"""Behaviour unchanged by a change: `python tests/same_behaviour.py OLD_CHECKOUT` runs paper-steps and
gravity-hold (with u_g) on both backends in OLD_CHECKOUT (its own .venv) and in this checkout, and
compares: every array of trajectory.npz bit for bit, every summary.json value to 1e-12 (but the
wall time and the real-time factor). Arrays or keys only one side has are listed, not judged (a
change may add some). Exit status 0 when nothing differs.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

NEW = Path(__file__).resolve().parents[1]
CASES = {"paper-steps": ["--scenario", "paper-steps"], "gravity-hold u_g": ["--scenario", "gravity-hold", "--u-g"]}
UNTIMED = ("wall_time_s", "real_time_factor")


def run(tree: Path, args: list[str], backend: str, out: Path) -> None:
    python = tree / ".venv" / "bin" / "python"
    cmd = [str(python), "-m", "blindgrasp", "run", *args, "--backend", backend, "--out", str(out), "--no-figures"]
    subprocess.run(cmd, cwd=tree, check=True, capture_output=True)


def differences(old: Path, new: Path) -> list[str]:
    found = []
    with np.load(old / "trajectory.npz") as a, np.load(new / "trajectory.npz") as b:
        for k in sorted(set(a.files) & set(b.files)):
            if not np.array_equal(a[k], b[k], equal_nan=True):
                found.append(f"array {k}")
        found += [f"(array only in {side}: {k})" for side, k in _only(a.files, b.files)]
    sa, sb = (json.loads((p / "summary.json").read_text()) for p in (old, new))
    for k in sorted(set(sa) & set(sb)):
        x, y = sa[k], sb[k]
        if k in UNTIMED:
            continue
        numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (x, y))
        if (numbers and abs(x - y) > 1e-12 * max(1.0, abs(x))) or (not numbers and x != y):
            found.append(f"summary {k}: {x!r} -> {y!r}")
    found += [f"(key only in {side}: {k})" for side, k in _only(sa, sb)]
    return found


def _only(a, b) -> list[tuple[str, str]]:
    return [("old", k) for k in sorted(set(a) - set(b))] + [("new", k) for k in sorted(set(b) - set(a))]


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    old_tree = Path(argv[0]).resolve()
    bad = 0
    with tempfile.TemporaryDirectory(prefix="blindgrasp-same-") as tmp:
        for name, args in CASES.items():
            for backend in ("mujoco", "paper"):
                outs = {side: Path(tmp) / f"{side}-{name}-{backend}".replace(" ", "-") for side in ("old", "new")}
                run(old_tree, args, backend, outs["old"])
                run(NEW, args, backend, outs["new"])
                found = differences(outs["old"], outs["new"])
                judged = [f for f in found if not f.startswith("(")]
                bad += bool(judged)
                print(
                    f"{name} on {backend}: {'the same' if not judged else 'DIFFERS'}"
                    + "".join(f"\n  {f}" for f in found)
                )
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
