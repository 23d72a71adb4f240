"""Benchmark: how fast can one address try tokens against ``driver-stub --token``? (issue 30)

Starts ``bertctl driver-stub --token`` in its own process, then hammers it from 127.0.0.1 with
THREADS clients that each connect, send a ``hello`` with a wrong token and read the answer,
for SECONDS. A ``wrong token`` answer is a token the stub checked; ``too many wrong tokens`` is
one it refused unchecked. Prints the hellos sent per second, the tokens checked per second
after the first few (the target: at most 10) and how many failures the stub logged.

Run: .venv/bin/python bench/bench_stub_bruteforce.py [--seconds 20] [--threads 8]
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for tests.*

from bench.machine import machine_line
from bertctl.testing.stub_rules import FREE_FAILURES
from tests.conftest import StubProcess

_TOKEN = "7391"


class Tally:
    """The answers, with the time of each checked token."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.sent = 0
        self.checked_at: list[float] = []

    def add(self, reason: str) -> None:
        with self.lock:
            self.sent += 1
            if reason == "wrong token":
                self.checked_at.append(time.perf_counter())


def _guess(host: str, port: int, guess: int) -> str:
    with socket.create_connection((host, port), timeout=5.0) as sock:
        hello = {"type": "hello", "protocol": 1, "token": f"{guess:04d}"}
        sock.sendall(json.dumps(hello).encode() + b"\n")
        line = sock.makefile("rb").readline()
    return json.loads(line).get("reason", "") if line else ""


def _hammer(host: str, port: int, first: int, step: int, until: float, tally: Tally) -> None:
    guess = first
    while time.perf_counter() < until:
        if f"{guess:04d}" != _TOKEN:
            tally.add(_guess(host, port, guess))
        guess += step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--threads", type=int, default=8)
    args = parser.parse_args()
    print(machine_line())
    stub = StubProcess("--token", _TOKEN)
    host, port = stub.address.rsplit(":", 1)
    tally = Tally()
    start = time.perf_counter()
    until = start + args.seconds
    workers = [
        threading.Thread(target=_hammer, args=(host, int(port), i, args.threads, until, tally))
        for i in range(args.threads)
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    elapsed_s = time.perf_counter() - start
    stub.stop()
    logged = stub.process.stderr.read().count("wrong token from")
    checked = tally.checked_at
    later = checked[FREE_FAILURES + 2 :]  # after the first few
    later_rate = (len(later) - 1) / (later[-1] - later[0]) if len(later) > 1 else 0.0
    print(
        f"{args.threads} clients from 127.0.0.1 for {elapsed_s:.1f} s: {tally.sent / elapsed_s:,.0f} hellos/s; "
        f"tokens checked {len(checked)} ({len(checked) / elapsed_s:.2f}/s overall, "
        f"{later_rate:.2f}/s after the first {FREE_FAILURES + 2}); failures logged by the stub {logged}"
    )


if __name__ == "__main__":
    main()
