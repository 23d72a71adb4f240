"""Benchmark: the hardware path's round trip over loopback, and the control rate it allows.

Starts ``bertctl driver-stub`` in a process of its own, connects the hardware backend, and times
command -> state round trips: (a) with a tiny hold (0.1 ms of simulated time), which is the
protocol and TCP cost; (b) with the 5 ms hold of bertctl's 200 Hz control loop, which adds the
stub's simulation of 5 physics steps. The achievable control rate is 1 / round trip; the
paper's tracking system limits the real robot to 60 Hz.

Run: .venv/bin/python bench/bench_hardware.py [--commands 2000]
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commands", type=int, default=2000)
    args = parser.parse_args()
    stub = subprocess.Popen(
        [sys.executable, "-m", "bertctl", "driver-stub", "--port", "0"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        address = re.search(r"listening on ([\d.]+:\d+)", stub.stderr.readline())[1]
        from bertctl.core.controller import CpgController
        from bertctl.core.cpg import CpgParams
        from bertctl.core.noise import NoiseSettings, sample_noise
        from bertctl.hardware.client import HardwareBackend

        backend = HardwareBackend(address)
        standing = CpgController("pronk", CpgParams(0, 0, 0, 10, 10), backend.geometry).standing_targets_rad()
        results = {}
        for label, hold_s in (("protocol only (0.1 ms hold)", 1e-4), ("200 Hz control step (5 ms hold)", 5e-3)):
            backend.reset(sample_noise(NoiseSettings(), np.random.default_rng(0)), standing)
            times = []
            for _ in range(args.commands):
                backend.command(standing)
                start = time.perf_counter()
                backend.advance(hold_s)
                times.append(time.perf_counter() - start)
            backend.end_trial()
            results[label] = times
        backend.close()
    finally:
        stub.terminate()
        stub.wait()
    for label, times in results.items():
        median, p99 = statistics.median(times), float(np.percentile(times, 99))
        print(
            f"{label}: round trip median {median * 1e3:.3f} ms, 99th percentile {p99 * 1e3:.3f} ms, "
            f"achievable control rate {1 / median:.0f} Hz (tracking limits the robot to 60 Hz)"
        )


if __name__ == "__main__":
    main()
