"""Benchmark: can silent sockets keep a client away from the driver stub? (issue 30)

Starts ``bertctl driver-stub`` in its own process, then an attacker in another that holds N
sockets open without a word and reconnects each as soon as the stub drops it (N = 8 and 64,
all from 127.0.0.1, as the client). Meanwhile bertctl's own client (``HardwareBackend``, which
does not retry) connects TRIES times, a quarter second apart; a try succeeds when it is
welcomed within 5 s. Prints, per N: tries, successes, the worst and the median time to welcome,
and how many connections the attacker made per second.

Run: .venv/bin/python bench/bench_stub_lockout.py [--tries 20] [--sockets 8 64]
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
import sys
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for tests.*

from bench.machine import machine_line
from bertctl.errors import BertctlError
from bertctl.hardware.client import HardwareBackend
from tests.conftest import StubProcess
from tests.test_stub_sessions import SilentFlood

_WELCOME_WITHIN_S = 5.0


def _attack(address: tuple[str, int], sockets: int, stop: Any, connects: Any) -> None:
    """The attacker's process: the flood until ``stop`` (an Event) is set; how many connections
    it made, into ``connects`` (a shared integer)."""
    flood = SilentFlood(address, sockets)
    stop.wait()
    flood.stop()
    connects.value = flood.connects


def _try(address: str) -> float | None:
    """Seconds to a welcome (None: refused, dropped or too slow)."""
    start = time.perf_counter()
    try:
        HardwareBackend(address).close()
    except BertctlError:
        return None
    took_s = time.perf_counter() - start
    return took_s if took_s <= _WELCOME_WITHIN_S else None


def run(stub: StubProcess, sockets: int, tries: int) -> None:
    host, port = stub.address.rsplit(":", 1)
    stop, connects = multiprocessing.Event(), multiprocessing.Value("q", 0)
    attacker = multiprocessing.Process(target=_attack, args=((host, int(port)), sockets, stop, connects))
    attacker.start()
    time.sleep(1.0)  # the flood is up
    start = time.perf_counter()
    times = []
    for _ in range(tries):
        times.append(_try(stub.address))
        time.sleep(0.25)
    elapsed_s = time.perf_counter() - start
    stop.set()
    attacker.join(timeout=30)
    welcomed = [t for t in times if t is not None]
    worst = f"{max(welcomed) * 1000:.1f} ms" if welcomed else "-"
    median = f"{statistics.median(welcomed) * 1000:.1f} ms" if welcomed else "-"
    rate = connects.value / (elapsed_s + 1.0)
    print(
        f"{sockets:3d} silent sockets: tries {tries}, welcomed within {_WELCOME_WITHIN_S:g} s {len(welcomed)}, "
        f"worst {worst}, median {median}; attacker connections {rate:,.0f}/s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tries", type=int, default=20)
    parser.add_argument("--sockets", type=int, nargs="+", default=[8, 64])
    args = parser.parse_args()
    print(machine_line())
    stub = StubProcess()
    drain = threading.Thread(target=stub.process.stderr.read, daemon=True)  # its log never fills the pipe
    drain.start()
    try:
        for sockets in args.sockets:
            run(stub, sockets, args.tries)
    finally:
        stub.stop()


if __name__ == "__main__":
    main()
