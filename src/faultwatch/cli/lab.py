"""The plant lab: ``faultwatch simulate``, ``faultwatch experiment`` and
``faultwatch demo``.

Holds the parsers and handlers of the lab commands, :func:`parse_fault` (the
``--fault TYPE[:SIGNAL]@START+DURATION[=VALUE]`` syntax) and :func:`run_demo`
(the README's main job, ``make demo``: the thesis re-run).

May import: the standard library and :mod:`faultwatch.exceptions` at module level;
:mod:`faultwatch.plants`, :mod:`faultwatch.studies.thesis`,
:mod:`faultwatch.studies.suite`, :mod:`faultwatch.studies.families` only inside the
handlers (and :mod:`faultwatch.live.plant` for ``simulate --serve opcua``). Nothing
in the library imports this module.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..exceptions import DataError

__all__ = ["add_parser", "parse_fault", "run_demo"]

_FAULT_TYPES = {
    "actuator-disconnection": ("ActuatorDisconnection", None),
    "actuator-offset": ("ActuatorOffset", "offset"),
    "actuator-gain": ("ActuatorGain", "gain"),
    "sensor-disconnection": ("SensorDisconnection", None),
    "sensor-bias": ("SensorBias", "bias"),
    "sensor-drift": ("SensorDrift", "slope"),
    "sensor-gain": ("SensorGain", "gain"),
    "load": ("LoadDisturbance", "amount"),
}


def parse_fault(text: str):
    """Parse ``TYPE[:SIGNAL]@START+DURATION[=VALUE]``, e.g.
    ``sensor-bias:speed@3+2=50``.

    Parameters
    ----------
    text : str
        ``TYPE`` is one of ``actuator-disconnection, actuator-offset, actuator-gain,
        sensor-disconnection, sensor-bias, sensor-drift, sensor-gain, load``;
        ``SIGNAL`` names the sensor for sensor faults; ``START`` and ``DURATION``
        are seconds (``DURATION`` may be ``end``); ``VALUE`` is the fault's size.

    Returns
    -------
    faultwatch.plants.Fault
    """
    from .. import plants

    try:
        head, _, value_text = text.partition("=")
        kind_signal, _, timing = head.partition("@")
        kind, _, signal = kind_signal.partition(":")
        start_text, _, duration_text = timing.partition("+")
        start = float(start_text)
    except ValueError:
        raise DataError(
            f"Cannot read fault {text!r}; write TYPE[:SIGNAL]@START+DURATION[=VALUE], "
            "e.g. sensor-bias:speed@3+2=50."
        ) from None
    if kind not in _FAULT_TYPES:
        raise DataError(
            f"Unknown fault type {kind!r}; expected one of {sorted(_FAULT_TYPES)}."
        )
    class_name, value_name = _FAULT_TYPES[kind]
    kwargs: dict[str, object] = {"start": start}
    if duration_text and duration_text != "end":
        kwargs["duration"] = float(duration_text)
    if kind.startswith("sensor"):
        if not signal:
            raise DataError(f"Fault {text!r} needs a signal: {kind}:SIGNAL@...")
        kwargs["signal"] = signal
    if value_name is not None:
        if not value_text:
            raise DataError(f"Fault {text!r} needs a size: ...={value_name.upper()}")
        kwargs[value_name] = float(value_text)
    return getattr(plants, class_name)(**kwargs)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .. import plants

    plant = plants.DCMotor() if args.plant == "motor" else plants.TankProcess()
    if args.serve and args.setpoint is None and args.input is None:
        # a live plant runs closed loop at the thesis' nominal point by default
        args.setpoint = "1112" if args.plant == "motor" else "5"
    if (args.setpoint is None) == (args.input is None):
        raise DataError(
            "Give exactly one of --setpoint (closed loop) and --input (open loop)."
        )

    def profile(text: str):
        if ":" in text:  # breakpoints t:v,t:v
            points = [
                tuple(float(x) for x in item.split(":")) for item in text.split(",")
            ]
            return plants.breakpoints(points)
        return plants.constant(float(text))

    if (args.output is None) == (args.serve is None):
        raise DataError("Give exactly one of -o/--output (a file) and --serve opcua.")
    if not args.speed > 0:
        raise DataError(f"--speed must be positive; got {args.speed:g}.")
    duration = args.duration
    if duration is None:
        duration = 600.0 if args.serve else 10.0
    faults = [parse_fault(item) for item in args.fault or []]
    loop = (
        {"setpoint": profile(args.setpoint)}
        if args.setpoint
        else {"u": profile(args.input)}
    )
    result = plants.simulate(
        plant, duration, faults=faults, rng=args.seed, initial=args.initial, **loop
    )
    if args.serve:
        return _serve_opcua(args, result.data, duration, len(faults))
    csv_path, labels_path = result.write(args.output, args.labels)
    print(
        f"simulated {args.plant} for {duration:g} s ({len(result.data)} samples, "
        f"{len(faults)} fault(s)); data {csv_path}, labels {labels_path}"
    )
    return 0


def _serve_opcua(args: argparse.Namespace, data, duration: float, n_faults: int) -> int:
    """``simulate --serve opcua``: publish the run in (scaled) real time."""
    from ..live.plant import serve_plant

    def ready(endpoint: str) -> None:
        print(
            f"simulated {args.plant}: OPC UA server on {endpoint} ({duration:g} s, "
            f"{len(data)} samples, {n_faults} fault(s), speed x{args.speed:g}); "
            "stop with Ctrl-C",
            flush=True,
        )

    published = serve_plant(
        data,
        name=args.plant,
        host=args.host,
        port=args.port,
        speed=args.speed,
        ready=ready,
    )
    print(f"simulated {args.plant}: {published} of {len(data)} samples published")
    return 0


def _cmd_experiment(args: argparse.Namespace) -> int:
    if args.which == "thesis":
        from ..studies.thesis import run_thesis

        paths = run_thesis(
            args.out,
            scale=args.scale,
            seed=args.seed,
            progress=lambda line: print(line, flush=True),
        )
        print(f"report: {paths['report']}")
        print(
            f"tables: {paths['table_5_1']}, {paths['table_5_2']}; "
            f"metrics: {paths['metrics']}"
        )
        return 0
    if args.which == "families":
        from ..studies.families import run_families

        result = run_families(
            args.out,
            detectors=("kalman",),
            quick=args.scale < 1,
            progress=lambda line: print(line, flush=True),
        )
        table = result["table"]
        print(table[table.plant == "all"].to_string(index=False))
        print(f"table: {result['csv']}; chart: {result['chart']}")
        return 0
    from ..studies.suite import run_suite

    paths = run_suite(
        args.out,
        quick=args.scale < 1,
        seed=args.seed,
        families=not args.no_families,
        progress=lambda line: print(line, flush=True),
    )
    print(f"report: {paths['report']}")
    print(f"scores: {paths['scores']}")
    if "families" in paths:
        table = paths["families"]
        print(table[table.plant == "all"].to_string(index=False))
    return 0


def run_demo(out: Path, *, quick: bool = False) -> int:
    """Re-run the thesis' experiments into ``out`` and say where the report is.

    Parameters
    ----------
    out : Path
        Output folder (created).
    quick : bool
        Shortened runs (a quarter of the thesis' durations).

    Returns
    -------
    int
        Exit code.
    """
    from ..studies.thesis import run_thesis

    print(f"faultwatch demo: re-running the thesis' experiments into {out}/")
    paths = run_thesis(
        out, scale=0.25 if quick else 1.0, progress=lambda line: print(line, flush=True)
    )
    print(f"report:  {paths['report']}")
    print(f"tables:  {paths['table_5_1']}, {paths['table_5_2']}")
    print(f"metrics: {paths['metrics']}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    return run_demo(Path(args.out), quick=args.quick)


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``simulate``, ``experiment`` and ``demo`` to the ``faultwatch`` command."""
    simulate = commands.add_parser(
        "simulate",
        help="simulate the DC motor or the pump/tank (CSV + labels JSON)",
        description="Simulate a plant of the thesis with optional faults. Faults: "
        "TYPE[:SIGNAL]@START+DURATION[=VALUE], e.g. sensor-bias:speed@3+2=50, "
        "actuator-disconnection@21.75+2, sensor-drift:level@30+end=0.05.",
    )
    simulate.add_argument("plant", choices=("motor", "tank"))
    simulate.add_argument("-o", "--output", help="CSV file to write")
    simulate.add_argument(
        "--labels", help="labels JSON (default: <output>.labels.json)"
    )
    simulate.add_argument(
        "--duration",
        type=float,
        default=None,
        help="seconds (default 10; 600 with --serve)",
    )
    simulate.add_argument(
        "--setpoint",
        help="closed loop: set-point (rpm or cm), a number or breakpoints t:v,t:v,... "
        "(--serve: default 1112 rpm / 5 cm, the thesis' nominal points)",
    )
    simulate.add_argument(
        "--input", help="open loop: input voltage, a number or t:v,..."
    )
    simulate.add_argument("--fault", action="append", help="a fault (repeatable)")
    simulate.add_argument("--initial", choices=("rest", "steady"), default="steady")
    simulate.add_argument("--seed", type=int, default=0)
    simulate.add_argument(
        "--serve",
        choices=("opcua",),
        help="instead of -o: run the plant live as an OPC UA server "
        "(nodes ns=2;s=PLANT.SIGNAL, browse names = the signals)",
    )
    simulate.add_argument(
        "--host", default="127.0.0.1", help="--serve: address (default 127.0.0.1)"
    )
    simulate.add_argument(
        "--port", type=int, default=4840, help="--serve: port (default 4840)"
    )
    simulate.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="--serve: simulated seconds per second (default 1: real time)",
    )
    simulate.set_defaults(handler=_cmd_simulate)

    experiment = commands.add_parser(
        "experiment",
        help="re-run the thesis' experiments or the scenario suite",
        description="'thesis' re-runs chapter 5 on the simulators; 'suite' runs the "
        "scenario suite comparing the thesis' detectors with faultwatch's default, "
        "and the held-out families study of the default (development vs held-out "
        "families and their gap); 'families' runs that study alone.",
    )
    experiment.add_argument("which", choices=("thesis", "suite", "families"))
    experiment.add_argument(
        "--no-families",
        action="store_true",
        help="suite: leave the held-out families study out (it adds about 5 min)",
    )
    experiment.add_argument("--out", required=True, help="output folder")
    experiment.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="time scale of the runs (shorter < 1, for quick checks)",
    )
    experiment.add_argument("--seed", type=int, default=0)
    experiment.set_defaults(handler=_cmd_experiment)

    demo = commands.add_parser(
        "demo",
        help="run the main job on built-in data",
        description="Run the built-in demonstration: the "
        "thesis' experiments on the simulators (make demo).",
    )
    demo.add_argument("--out", default="out/demo", help="output folder")
    demo.add_argument("--quick", action="store_true", help="shortened runs")
    demo.set_defaults(handler=_cmd_demo)
