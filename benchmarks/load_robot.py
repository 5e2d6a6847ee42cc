"""Time to load each registry arm (``load_robot(name)``), first call and repeated calls.

Run: ``python benchmarks/load_robot.py [--repeats 20]``. Prints milliseconds per arm: the
first load in this process (mesh look-ups on disk) and the best of the repeated loads.
"""

from __future__ import annotations

import argparse
import time

from lumptrack.model.robots import load_robot, robot_names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    print(f"{'robot':<16} {'first [ms]':>11} {f'best of {args.repeats} [ms]':>18}")
    for name in robot_names():
        start = time.perf_counter()
        load_robot(name)
        first = time.perf_counter() - start
        best = float("inf")
        for _ in range(args.repeats):
            start = time.perf_counter()
            load_robot(name)
            best = min(best, time.perf_counter() - start)
        print(f"{name:<16} {first * 1e3:>11.2f} {best * 1e3:>18.2f}")


if __name__ == "__main__":
    main()
