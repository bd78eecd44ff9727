"""The command line's shared options (typer annotations), for :mod:`skyform.cli.app`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from skyform.core.params import Method

MethodOpt = Annotated[
    Method | None,
    typer.Option("--method", "-m", help="traditional or improved (default: the scenario's)"),
]


WorkersOpt = Annotated[
    int | None,
    typer.Option(
        "--workers",
        min=1,
        help="plan on a local Dask cluster of N processes (1: in this process; default: this "
        "process for a handful of plans, else one worker per core)",
    ),
]
SchedulerOpt = Annotated[
    str | None,
    typer.Option("--scheduler", help="plan on a running Dask cluster: tcp://HOST:PORT"),
]


ResultArg = Annotated[Path, typer.Argument(help="a result folder written by skyform run --out")]


# the limits, spelled out (not made by a function) so that type checkers read them as types
MinDistanceOpt = Annotated[
    float | None,
    typer.Option(
        "--min-distance", help="smallest drone-drone distance [m] (default: the scenario's)"
    ),
]
MinClearanceOpt = Annotated[
    float | None,
    typer.Option(
        "--min-clearance",
        help="smallest distance to an obstacle's solid [m] (default: the scenario's)",
    ),
]
MaxAltitudeOpt = Annotated[
    float | None, typer.Option("--max-altitude", help="highest Z [m] (default: the scenario's)")
]
MaxSpeedXYOpt = Annotated[
    float | None,
    typer.Option("--max-speed-xy", help="horizontal speed [m/s] (default: the scenario's)"),
]
MaxSpeedZOpt = Annotated[
    float | None,
    typer.Option("--max-speed-z", help="vertical speed [m/s] (default: the scenario's)"),
]
MaxAccelerationOpt = Annotated[
    float | None,
    typer.Option("--max-acceleration", help="acceleration [m/s^2] (default: the scenario's)"),
]
RateOpt = Annotated[float, typer.Option("--rate", help="samples per second of the timed show")]
ToleranceOpt = Annotated[
    float,
    typer.Option("--tolerance", min=0.001, max=1.0, help="Bézier fit tolerance [m]"),
]


FramesOpt = Annotated[
    int, typer.Option("--max-frames", min=2, max=5000, help="at most this many frames")
]
DronesOpt = Annotated[
    int, typer.Option("--max-drones", min=1, help="draw at most this many drones")
]


# The option of each limit, for error messages that name what the user typed.
LIMIT_OPTIONS = {
    "min_distance": "--min-distance",
    "min_clearance": "--min-clearance",
    "max_altitude": "--max-altitude",
    "max_speed_xy": "--max-speed-xy",
    "max_speed_z": "--max-speed-z",
    "max_acceleration": "--max-acceleration",
}


def limit_options(values: dict) -> dict:
    """The limit options among ``values`` (e.g. a command's ``locals()``), None ones dropped."""
    return {k: v for k, v in values.items() if k in LIMIT_OPTIONS and v is not None}
