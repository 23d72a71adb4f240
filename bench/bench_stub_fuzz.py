"""Benchmark: the protocol fuzzer of tests/test_stub_fuzz.py with a longer budget.

Runs the same Hypothesis cases against one in-process driver stub on loopback (random frames
at every field, before the hello, before the first reset, armed), checks the stub after each
(it still serves a correct client, its watchdog latches, no motor above 4 rad/s, no handler
error logged) and, unlike the test, keeps going after a case breaks: it prints how many cases
ran, how many broke, and the first few failures.

Run: .venv/bin/python bench/bench_stub_fuzz.py [--examples 600] [--seconds 100]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for tests.test_stub_fuzz

from hypothesis import Phase, given, settings

from tests.test_stub_fuzz import FUZZ_SETTINGS, Case, cases, check_stub, fuzzed_stub, run_case


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=600, help="cases to generate")
    parser.add_argument("--seconds", type=float, default=100.0, help="stop generating after this long")
    args = parser.parse_args()
    ran, broke, stages, replies = 0, [], Counter(), Counter()
    start = time.perf_counter()
    with fuzzed_stub() as fuzzed:

        @settings(FUZZ_SETTINGS, max_examples=args.examples, phases=(Phase.generate,))
        @given(case=cases)
        def one(case: Case) -> None:
            nonlocal ran
            if time.perf_counter() - start > args.seconds:
                return
            ran += 1
            stages[case.stage] += 1
            try:
                replies.update(reply["type"] for reply in run_case(fuzzed.stub, case))
                check_stub(fuzzed)
            except Exception as exc:  # count it and go on: the bench reports, the test stops
                broke.append((case, repr(exc)[:300]))
                fuzzed.errors.records.clear()  # so that the next case is judged on its own
                fuzzed.spy.max_radps = fuzzed.stub.max_commanded_velocity_radps = 0.0

        one()
    elapsed = time.perf_counter() - start
    print(f"cases run: {ran}, broke: {len(broke)}, in {elapsed:.1f} s ({ran / elapsed:.1f} cases/s)")
    print("stages: " + ", ".join(f"{k} {v}" for k, v in sorted(stages.items())))
    print("replies: " + ", ".join(f"{k} {v}" for k, v in sorted(replies.items())))
    print(
        f"largest commanded motor velocity: {fuzzed.stub.max_commanded_velocity_radps:.3f} rad/s by the stub's count, "
        f"{fuzzed.spy.max_radps:.3f} rad/s measured at the simulated motors (cap 4)"
    )
    for case, error in broke[:5]:
        print(f"BROKE at stage {case.stage} with {[line[:80] for line in case.lines]}: {error}")


if __name__ == "__main__":
    main()
