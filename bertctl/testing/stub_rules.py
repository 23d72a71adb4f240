"""What the driver stub allows: how it listens and behaves (``StubSettings``), the rules at
its front door (``SessionRules``: deadlines, eviction, connections per address) and the
wrong-token backoff (``TokenBackoff``). ``stub_server`` enforces them; docs/hardware.md,
"Sessions", says why each is what it is."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from bertctl import defaults
from bertctl.errors import ConfigError
from bertctl.hardware.protocol import check_host, is_loopback

if TYPE_CHECKING:
    from bertctl.core.model import RobotModel

__all__ = ["FREE_FAILURES", "MAX_PENDING", "SessionRules", "StubSettings", "TokenBackoff"]

log = logging.getLogger(__name__)

MAX_PENDING = 128  # connections waiting to say hello, all addresses together
FREE_FAILURES = 3  # wrong tokens in a row an address may send before it is slowed down
_FIRST_DELAY_S, _MAX_DELAY_S = 0.1, 2.0  # the wrong-token backoff: doubling from, up to
_FORGET_S = 60.0  # an address with no wrong token for this long starts afresh


@dataclass(frozen=True)
class SessionRules:
    """How long clients may take and hold the robot (seconds), and how many one address may open.

    ``hello_deadline_s``: the whole ``hello``, from connecting; ``idle_timeout_s``: each later
    whole frame; ``evict_idle_s``: a holder that has not moved the robot (a command it took) for
    this long gives it up to a waiting client; ``max_unarmed_s``: a holder that has not moved
    the robot for this long is dropped, whoever waits;
    ``max_per_address``: connections at once from one peer address (before and after hello).
    """

    hello_deadline_s: float = 2.0
    idle_timeout_s: float = 30.0
    evict_idle_s: float = 2.0
    max_unarmed_s: float = 300.0
    max_per_address: int = 32

    def __post_init__(self) -> None:
        times = (self.hello_deadline_s, self.idle_timeout_s, self.evict_idle_s, self.max_unarmed_s)
        if not min(times) > 0:
            raise ConfigError("hello_deadline_s, idle_timeout_s, evict_idle_s and max_unarmed_s must be positive")
        if not 2 <= self.max_per_address <= MAX_PENDING:
            raise ConfigError(f"max_per_address must be in 2..{MAX_PENDING}, got {self.max_per_address}")

    def eviction(self, idle_s: float, someone_waits: bool) -> str | None:
        """Why a holder that has not moved the robot for ``idle_s`` must give it up (None: it keeps it)."""
        if idle_s >= self.max_unarmed_s:
            return f"the robot not moved for {self.max_unarmed_s:g} s"
        if someone_waits and idle_s >= self.evict_idle_s:
            return f"the robot not moved for {idle_s:.1f} s while another client waited"
        return None


class TokenBackoff:
    """Wrong tokens per peer address: after ``FREE_FAILURES`` in a row, the next check waits
    0.1 s, doubling up to 2 s; a success (or a minute without failures) starts afresh."""

    def __init__(self, clock: Callable[[], float]) -> None:
        self.clock = clock
        self._failures: dict[str, tuple[int, float]] = {}  # address: (in a row, when the next check may run)

    def wait_s(self, address: str) -> float:
        """How long ``address`` must wait before its next token is checked (0: check it now)."""
        allowed_at = self._failures.get(address, (0, 0.0))[1]
        return max(0.0, allowed_at - self.clock())

    def failed(self, address: str) -> None:
        """A wrong token from ``address``: count it, log it, slow the address down."""
        now = self.clock()
        self._forget(now)
        failures = self._failures.get(address, (0, 0.0))[0] + 1
        slowed = failures - FREE_FAILURES  # failures past the free ones
        delay_s = 0.0 if slowed <= 0 else min(_FIRST_DELAY_S * 2 ** (slowed - 1), _MAX_DELAY_S)
        self._failures[address] = (failures, now + delay_s)
        log.warning("wrong token from %s (%d in a row; next check in %.1f s)", address, failures, delay_s)

    def succeeded(self, address: str) -> None:
        """The right token from ``address``: its failures are forgotten."""
        self._failures.pop(address, None)

    def _forget(self, now: float) -> None:
        stale = [a for a, (_, allowed_at) in self._failures.items() if now - allowed_at > _FORGET_S]
        for address in stale:
            del self._failures[address]


@dataclass(frozen=True)
class StubSettings:
    """How the stub listens and behaves.

    ``watchdog_s``: armed and no command for this long, the robot holds and latches (the
    protocol's 100 ms by default; ``--watchdog-ms``);
    ``hello_deadline_s``: how long a client has to send its whole ``hello``;
    ``idle_timeout_s``: how long an authenticated client may take to send its next whole frame;
    ``evict_idle_s``: a holder that has not moved the robot (a command it took) for this long
    gives it up to a waiting client, whatever keepalives it sends; ``max_unarmed_s``: one that
    has not moved it for this long is dropped, whoever waits;
    ``max_per_address``: connections at once from one peer address (``stub_server``);
    ``model``: the robot model of the simulation behind it (a name or a model file; None: the
    default model).
    """

    host: str = defaults.STUB_HOST
    port: int = defaults.STUB_PORT
    token: str | None = None
    allow_remote: bool = False
    realtime: bool = False
    watchdog_s: float = defaults.STUB_WATCHDOG_S
    robot_id: str = "bert-stub"
    injections: tuple[tuple[str, int], ...] = field(default_factory=tuple)
    hello_deadline_s: float = SessionRules.hello_deadline_s
    idle_timeout_s: float = SessionRules.idle_timeout_s
    evict_idle_s: float = SessionRules.evict_idle_s
    max_unarmed_s: float = SessionRules.max_unarmed_s
    max_per_address: int = SessionRules.max_per_address
    model: RobotModel | None = None  # resolved by the caller (None: the default)

    def __post_init__(self) -> None:
        check_host(self.host, "--host")  # a 64-character label made the socket library raise UnicodeError
        if not is_loopback(self.host):
            if not self.allow_remote:
                raise ConfigError(f"refusing to listen on {self.host}: not loopback (pass --allow-remote and --token)")
            if not self.token:
                raise ConfigError("--allow-remote needs a shared --token")
        if not 0 <= self.port < 65536:
            raise ConfigError(f"--port must be in 0..65535, got {self.port}")
        if not self.watchdog_s > 0:
            raise ConfigError("watchdog_s must be positive")
        self.rules()  # checks the session rules

    def rules(self) -> SessionRules:
        """The front door's rules (``SessionRules``, enforced by ``stub_server``).

        Raises:
            ConfigError: a time that is not positive, a per-address limit out of range.
        """
        return SessionRules(
            hello_deadline_s=self.hello_deadline_s,
            idle_timeout_s=self.idle_timeout_s,
            evict_idle_s=self.evict_idle_s,
            max_unarmed_s=self.max_unarmed_s,
            max_per_address=self.max_per_address,
        )
