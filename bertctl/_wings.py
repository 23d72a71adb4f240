"""bertctl's wings, bottom to top, and what each stands on: the one statement of the import order.

A wing may import the wings it stands on and, through them, every wing below those; nothing
else (``tests/test_architecture.py`` checks every import of the package against it, and that
``docs/architecture.md`` states the same table). Two wings where neither lies beneath the other
import neither: testing and the wings from study up to report; rl beside optimize and
calibrate; report beside optimize and calibrate. No imports here, so that anything, the test
included, can read it without numpy.
"""

__all__ = ["FOUNDATION", "WINGS", "may_import"]

# (wing, the wings directly beneath it), bottom to top.
WINGS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("core", ()),
    ("hardware", ("core",)),
    ("robot", ("hardware",)),
    ("testing", ("robot",)),  # stand-ins for tests and users: only the CLI imports them
    ("study", ("robot",)),
    ("optimize", ("study",)),
    ("calibrate", ("optimize",)),  # reuses optimize's seeding and trial states
    ("rl", ("study",)),  # beside optimize and calibrate: imports neither
    ("report", ("rl",)),  # reads optimization studies through study, never optimize's code
    ("pipeline", ("calibrate", "report")),  # demo and reproduce: optimize, evaluate, train, report
    ("cli", ("pipeline", "testing")),
)
# Modules outside the wings that any module may import, and that import nothing of a wing:
# BertctlError and its exit codes, the lazy exports, this table, the commands' defaults
# (``bertctl`` is ``__version__``).
FOUNDATION: tuple[str, ...] = ("bertctl", "bertctl.errors", "bertctl._lazy", "bertctl._wings", "bertctl.defaults")


def may_import(wing: str) -> frozenset[str]:
    """The wings ``wing`` may import besides itself and the foundation: those it stands on and
    everything they may import.

    Raises:
        KeyError: ``wing`` is none of ``WINGS``.
    """
    beneath = dict(WINGS)
    found: set[str] = set()
    todo = list(beneath[wing])
    while todo:
        below = todo.pop()
        if below not in found:
            found.add(below)
            todo.extend(beneath[below])
    return frozenset(found)
