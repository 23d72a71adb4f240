"""Benchmark: the malicious-driver fuzzer of tests/test_driver_fuzz.py with a larger count.

Runs the same Hypothesis cases (a normal session of bert with one frame perturbed so that it no
longer describes bert) against bertctl's client and, unlike the test, keeps going after a case
breaks: it prints how many cases ran, how many held (a fault or a refusal, no target past
bert's limits) and how many broke (a finished trial, a target past the limits, any other
exception), how they ended, and the first few failures. Then it times the issue's
1,000-tracking-samples-per-frame driver: a whole optimization trial on it, wall time and peak
memory (before the fix: 42 s and 815 MB for one 5 s trial).

Run: .venv/bin/python bench/bench_driver_fuzz.py [--examples 5000]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for tests.*

from hypothesis import Phase, given, settings

from tests.fake_driver import fake_driver, sample_at
from tests.test_driver_fuzz import FUZZ_SETTINGS, Case, cases, run_case


def fuzz(examples: int) -> None:
    ran, outcomes, families, broke = 0, Counter(), Counter(), []
    start = time.perf_counter()
    with fake_driver() as driver:

        @settings(FUZZ_SETTINGS, max_examples=examples, phases=(Phase.generate,))
        @given(case=cases)
        def one(case: Case) -> None:
            nonlocal ran
            ran += 1
            families[case.kind if case.kind != "state" else case.label.split(":")[0]] += 1
            try:
                outcomes[run_case(driver, case).split(":")[0]] += 1
            except Exception as exc:  # count it and go on: the bench reports, the test stops
                broke.append((case, repr(exc)[:300]))

        one()
    elapsed = time.perf_counter() - start
    print(f"cases: {ran}, held: {ran - len(broke)}, broke: {len(broke)}, in {elapsed:.1f} s")
    print("perturbed: " + ", ".join(f"{k} {v}" for k, v in sorted(families.items())))
    print("ended as: " + ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())))
    for case, error in broke[:5]:
        print(f"  broke: {case!r}: {error}")


def many_samples_trial() -> None:
    import optuna

    from bertctl.core.config import load_gait
    from bertctl.hardware.client import HardwareBackend, HardwareFault
    from bertctl.optimize.objective import Objective

    def thousand(request: dict, reply: dict) -> dict | None:
        if reply["type"] != "state":
            return None
        end_s = reply["state"]["t"]
        return {**reply, "tracking": [sample_at(end_s - 0.005 + i * 5e-6) for i in range(1000)]}

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    before_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.perf_counter()
    with fake_driver(thousand) as driver:
        backend = HardwareBackend(driver.address)
        study = optuna.create_study(direction="maximize")
        study.optimize(Objective(load_gait("trot"), backend, 0), n_trials=1, catch=(HardwareFault,))
        backend.close()
    trial = study.trials[0]
    print(
        f"1,000 samples per state frame: trial {trial.state.name} ({trial.user_attrs.get('fault')}) after "
        f"{len(driver.commands)} command(s), {time.perf_counter() - start:.3f} s, peak memory "
        f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB "
        f"(+{(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before_kb) / 1024:.1f} MB)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=5000, help="cases to generate")
    args = parser.parse_args()
    fuzz(args.examples)
    many_samples_trial()


if __name__ == "__main__":
    main()
