"""`make test-stress`: the suite N times in a row, with K CPU-bound processes beside it, to find a
test that fails only under load (a test that does is a bug: find its cause).

    python tests/stress.py --runs 3 --hogs 2 [-- pytest arguments]

It starts the hogs itself (each spins one core until it is told to stop), runs the suite as
`make test` does (the kernels compiled once first), and stops the hogs however it ends (Ctrl+C
included). One line per run (passed, failed, its seconds) and the failures' names; the exit status
is 0 only when every run passed.
"""

from __future__ import annotations

import argparse
import multiprocessing
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTEST = ["-m", "pytest", "-q", "--dist", "loadgroup", "-p", "no:cacheprovider"]


def _spin(stop) -> None:
    """One core, busy, until `stop` is set (checked every few million additions)."""
    x = 0
    while not stop.is_set():
        for _ in range(2_000_000):
            x += 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3, help="how many times the suite runs (default 3)")
    parser.add_argument("--hogs", type=int, default=2, help="CPU-bound processes beside it (default 2)")
    parser.add_argument("--workers", type=int, default=3, help="pytest-xdist workers (default 3, as make test)")
    parser.add_argument("pytest_args", nargs="*", help="more arguments for pytest (after --)")
    args = parser.parse_args(argv)
    if not 1 <= args.runs <= 100 or not 0 <= args.hogs <= 64 or not 1 <= args.workers <= 16:
        parser.error("--runs in [1, 100], --hogs in [0, 64], --workers in [1, 16]")
    subprocess.run(
        [sys.executable, "-c", "from blindgrasp.sim.backends import compile_kernels; compile_kernels()"],
        cwd=ROOT,
        check=True,
    )
    stop = multiprocessing.Event()
    hogs = [multiprocessing.Process(target=_spin, args=(stop,), daemon=True) for _ in range(args.hogs)]
    for hog in hogs:
        hog.start()
    failures: list[tuple[int, list[str]]] = []
    try:
        for run in range(1, args.runs + 1):
            start = time.monotonic()
            done = subprocess.run(
                [sys.executable, *PYTEST, "-n", str(args.workers), *args.pytest_args],
                cwd=ROOT,
                capture_output=True,
                text=True,
            )
            seconds = time.monotonic() - start
            tail = done.stdout.strip().splitlines()[-1:] or [""]
            failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", done.stdout, flags=re.MULTILINE)
            print(f"run {run}/{args.runs} with {args.hogs} hogs: {tail[0]} ({seconds:.0f} s)", flush=True)
            for name in failed:
                print(f"  {name}", flush=True)
            if done.returncode != 0:
                failures.append((run, failed))
                (ROOT / f".stress-run-{run}.log").write_text(done.stdout + done.stderr)
                print(f"  the whole output: {ROOT / f'.stress-run-{run}.log'}", flush=True)
    finally:
        stop.set()
        for hog in hogs:
            hog.join(5)
            if hog.is_alive():
                hog.kill()
    print(f"{args.runs - len(failures)} of {args.runs} runs passed with {args.hogs} CPU-bound processes beside them")
    return 0 if not failures else 1


if __name__ == "__main__":
    raise SystemExit(main())
