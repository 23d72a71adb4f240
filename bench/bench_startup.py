"""How long bertctl takes to start: best-of-N wall times of whole commands, each a fresh process.

    python bench/bench_startup.py [--repeat 5] [--checkout PATH]

Prints, for ``bertctl --help``, ``bertctl simulate --help`` and ``bertctl simulate trot`` (one
5 s trial on the default model), the best and the median wall time from the process's start to
its exit, the time to its first line of output, and its CPU time (user and system: its wall time
on a core of its own, which a loaded machine does not give it); then where ``simulate trot``'s time goes:
the interpreter, the CLI's imports, typer's parsing of a command's options (it builds them
with pydantic, which ``--help`` does not load), the simulator's imports, building the robot, and
the trial itself (the ``wall time (s)`` row of the table it prints). The targets
(issue 26): ``--help`` within 0.3 s, the first line of any command within 0.5 s, ``simulate trot``
within 1.0 s, on a quiet core. ``--checkout`` times another checkout's bertctl (an older commit's
worktree) with this script, for a before/after on the same machine.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = (("--help",), ("simulate", "--help"), ("simulate", "trot"))
# simulate trot's stages, each run in a fresh interpreter after the ones above it
STAGES = (
    ("import the CLI (bertctl.cli)", "import bertctl.cli"),
    ("typer's option parsing (imports pydantic)", "import typer._adapters"),
    ("import the simulation (robot.simulation)", "import bertctl.robot.simulation"),
    ("import PyBullet's backend (pybullet_sim)", "import bertctl.robot.pybullet_sim"),
    (
        "build the default robot (sim_backend)",
        "from bertctl.robot.factory import sim_backend; sim_backend(None).close()",
    ),
)


def use_checkout(checkout: Path) -> None:
    """Time ``checkout``'s bertctl: first on the path of every process started, run from it (as the
    tests run it)."""
    os.environ["PYTHONPATH"] = f"{checkout}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"
    os.chdir(checkout)


class Run(NamedTuple):
    """One process: seconds to its exit and to its first line of output, its CPU seconds (user and
    system: what it would take on a core of its own), and what it printed."""

    wall_s: float
    first_line_s: float
    cpu_s: float
    output: str


def timed(argv: list[str]) -> Run:
    """Run ``argv`` once (stdout and stderr together)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    first = proc.stdout.readline()
    first_s = time.perf_counter() - start
    rest = proc.stdout.read()
    if proc.wait() != 0:
        raise SystemExit(f"{' '.join(argv)} failed:\n{first}{rest}")
    wall_s = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return Run(wall_s, first_s, cpu_s, first + rest)


def stage_s(statements: list[str], repeat: int) -> float:
    """Best-of-``repeat`` seconds of ``statements`` in a fresh interpreter, its start excluded."""
    code = f"import time; t = time.perf_counter(); {'; '.join(statements)}; print(time.perf_counter() - t)"
    return min(float(timed([sys.executable, "-c", code]).output) for _ in range(repeat))


def trial_wall_s(output: str) -> float | None:
    """The ``wall time (s)`` row of simulate's table: the trial alone."""
    match = re.search(r"wall time \(s\)\s*│?\s*([0-9.]+)", output)
    return float(match.group(1)) if match else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--checkout", type=Path, default=ROOT, help="the bertctl checkout to time (default: this one)")
    args = parser.parse_args()
    repeat, checkout = args.repeat, args.checkout.resolve()
    use_checkout(checkout)
    print(
        f"bertctl start-up of {checkout}, best of {repeat} (median), python {sys.version.split()[0]}, "
        f"load {os.getloadavg()[0]:.2f}"
    )
    print(f"{'command':<28}{'to exit (s)':>18}{'first line (s)':>18}{'CPU (s)':>18}")
    outputs = {}
    for command in COMMANDS:
        runs = [timed([sys.executable, "-m", "bertctl", *command]) for _ in range(repeat)]
        outputs[command] = runs[-1].output
        cells = [[run.wall_s for run in runs], [run.first_line_s for run in runs], [run.cpu_s for run in runs]]
        shown = " ".join(("bertctl", *command))
        print(f"{shown:<28}" + "".join(f"{min(c):>9.3f} ({statistics.median(c):.3f})" for c in cells))
    print("\nwhere simulate trot's time goes (best of each; each stage after those above it):")
    start_s = min(timed([sys.executable, "-c", "pass"]).wall_s for _ in range(repeat))
    print(f"  {'start and stop the interpreter':<44}{start_s:>7.3f} s")
    done_s = 0.0
    for stage, (what, _) in enumerate(STAGES):
        total_s = stage_s([statement for _, statement in STAGES[: stage + 1]], repeat)
        print(f"  {what:<44}{total_s - done_s:>7.3f} s")
        done_s = total_s
    trial = trial_wall_s(outputs[("simulate", "trot")])
    print(f"  {'the 5 s trial itself (its wall time row)':<44}{trial if trial is not None else float('nan'):>7.3f} s")


if __name__ == "__main__":
    main()
