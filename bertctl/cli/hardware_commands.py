"""The ``driver-stub`` command: a stand-in for bert's robot driver, for tests and dry runs."""

from __future__ import annotations

from typing import Annotated

import typer

from bertctl import defaults
from bertctl.cli.options import EngineOpt, ModelOpt, TokenOpt
from bertctl.cli.output import stderr

__all__ = ["driver_stub"]

HostOpt = Annotated[str, typer.Option(help="Address to listen on (loopback unless --allow-remote).")]
PortOpt = Annotated[int, typer.Option(help="Port to listen on (0: any free port, printed at start).")]
AllowRemoteOpt = Annotated[bool, typer.Option("--allow-remote", help="Listen on a non-loopback address.")]
RealtimeOpt = Annotated[bool, typer.Option("--realtime", help="Run the simulation in real time.")]
WatchdogOpt = Annotated[
    int,
    typer.Option(
        "--watchdog-ms",
        min=1,
        help="Armed and no command for this long: the motors hold and the fault latches. Off "
        "--realtime, counted from the stub's reply (its own physics time is not the client's).",
    ),
]
InjectOpt = Annotated[
    list[str] | None,
    typer.Option(
        help="Inject a fault after N commands: FAULT@N (drop_frames, late_frames, "
        "tracking_loss, joint_limit, die); repeatable."
    ),
]


def driver_stub(
    host: HostOpt = defaults.STUB_HOST,
    port: PortOpt = defaults.STUB_PORT,
    token: TokenOpt = None,
    allow_remote: AllowRemoteOpt = False,
    realtime: RealtimeOpt = False,
    inject: InjectOpt = None,
    model: ModelOpt = None,
    engine: EngineOpt = None,
    watchdog_ms: WatchdogOpt = round(defaults.STUB_WATCHDOG_S * 1000),
) -> None:
    """Serve a stand-in for bert's robot driver, backed by the simulated robot (--model, --engine: which one).

    It speaks protocol v1 over TCP and enforces the velocity cap, the joint limits, a watchdog
    (100 ms by default) and a latched e-stop.

    Example: bertctl driver-stub --port 7770 --inject tracking_loss@2000
    """
    from bertctl.core.model import load_model
    from bertctl.testing import DriverStub, StubSettings, parse_injection

    settings = StubSettings(
        host=host,
        port=port,
        token=token,
        allow_remote=allow_remote,
        realtime=realtime,
        watchdog_s=watchdog_ms / 1000,
        injections=tuple(parse_injection(i) for i in inject or ()),
        model=model if engine is None else (model or load_model()).with_engine(engine),
    )
    stub = DriverStub(settings)
    stderr.print(f"driver stub listening on {stub.address[0]}:{stub.address[1]}", highlight=False)
    stub.serve_forever()
