"""The command line: ``isolator-tmm simulate`` and ``isolator-tmm static``.

Every failure the user can cause (a bad option, value or config file) ends as one line on
stderr and exit status 2, with no traceback and no output file left behind; a solver that
diverges ends as one line and status 1. A traceback means a bug in the program.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import NoReturn

import numpy as np

from . import __version__
from .excitation import paper_base_motion
from .io import write_csv
from .layout import output_names
from .model import IsolatorModel, ModelError, load_model
from .outputs import output_unit

PROG = "isolator-tmm"
EXIT_SOLVER = 1
EXIT_USAGE = 2


class CliError(Exception):
    """A failure to report as one line on stderr with the given exit status."""

    def __init__(self, message: str, status: int = EXIT_USAGE) -> None:
        super().__init__(message)
        self.status = status


class _ArgumentParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors raise CliError instead of printing usage and exiting."""

    def error(self, message: str) -> NoReturn:
        raise CliError(f"{message} (see '{self.prog} --help')")


def build_parser() -> argparse.ArgumentParser:
    """The parser of the isolator-tmm command line, with its two subcommands."""
    parser = _ArgumentParser(
        prog=PROG,
        description="3-UPU parallel vibration isolator solved by the discrete-time "
                    "transfer matrix method (DT-TMM).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    model_options = _ArgumentParser(add_help=False)
    group = model_options.add_argument_group("model")
    group.add_argument("--config", metavar="FILE.toml", type=Path,
                       help="model description (TOML); default: the MODEL.md benchmark")
    group.add_argument("--k-axial", metavar="N/m", type=float,
                       help="motor axial stiffness, overrides motor.k_axial")
    group.add_argument("--c-axial", metavar="N*s/m", type=float,
                       help="motor axial damping, overrides motor.c_axial")

    sim = commands.add_parser(
        "simulate", parents=[model_options],
        help="run the paper's eq. 22 base motion and write or summarise the outputs",
        description="Simulate the paper's eq. 22 base motion from static equilibrium. "
                    "Prints min/max/final of every output; --out writes every sample.")
    group = sim.add_argument_group("time stepping")
    group.add_argument("--t-end", metavar="s", type=float, help="overrides solver.t_end")
    group.add_argument("--dt", metavar="s", type=float, help="overrides solver.dt")
    group.add_argument("--output-interval", metavar="s", type=float,
                       help="overrides solver.output_interval (must be >= dt)")
    group = sim.add_argument_group("output files")
    group.add_argument("--out", metavar="FILE.csv", type=Path,
                       help="write a CSV: time, then every output, one row per sample")
    group.add_argument("--plot", metavar="FILE.png", type=Path,
                       help="write a PNG of platform pose, branch 1 and base forces")
    sim.set_defaults(handler=run_simulate)

    static = commands.add_parser(
        "static", parents=[model_options],
        help="print the static equilibrium under gravity",
        description="Static equilibrium under gravity with the base at its reference pose.")
    static.add_argument("--json", action="store_true",
                        help="print one JSON object keyed by the output names")
    static.set_defaults(handler=run_static)
    return parser


def model_from_args(args: argparse.Namespace) -> IsolatorModel:
    """The model of --config (or the default) with the command-line overrides applied.

    The overrides go through IsolatorModel.with_* so that a refused value is reported
    under its config key (e.g. motor.k_axial), the same name a config file uses.
    """
    model = load_model(args.config) if args.config is not None else IsolatorModel()
    motor = _given(args, "k_axial", "c_axial")
    if motor:
        model = model.with_motor(**motor)
    solver = _given(args, "t_end", "dt", "output_interval")
    if solver:
        model = model.with_solver(**solver)
    return model


def _given(args: argparse.Namespace, *fields: str) -> dict[str, float]:
    """{field: value} of the options that were given; each option's dest is its field."""
    values = {f: getattr(args, f, None) for f in fields}
    return {f: v for f, v in values.items() if v is not None}


def run_simulate(args: argparse.Namespace) -> int:
    """The simulate command: eq. 22 base motion, then CSV, PNG and a summary."""
    model = model_from_args(args)
    for option, path in (("--out", args.out), ("--plot", args.plot)):
        if path is not None:
            _check_output_path(option, path)
    # imported here so that --help and refused input answer without loading the solver
    from .simulation import SimulationError, simulate

    try:
        result = simulate(model, paper_base_motion(), progress=True)
    except SimulationError as exc:
        raise CliError(f"simulation failed: {exc}", EXIT_SOLVER) from None
    names = output_names(model.branch_count)
    if args.out is not None:
        _write(args.out, lambda: write_csv(
            args.out, ["time", *names], [result.time, *(result.outputs[n] for n in names)]))
    if args.plot is not None:
        from .plotting import save_simulation_plot

        _write(args.plot, lambda: save_simulation_plot(args.plot, result.time,
                                                       result.outputs))
    print(summary_table(result.time, result.outputs, names))
    for path in (args.out, args.plot):
        if path is not None:
            print(f"wrote {path}")
    return 0


def run_static(args: argparse.Namespace) -> int:
    """The static command: the equilibrium as a table or as one JSON object."""
    model = model_from_args(args)
    from .simulation import SimulationError, static_equilibrium

    try:
        values = static_equilibrium(model)
    except SimulationError as exc:
        raise CliError(f"static equilibrium failed: {exc}", EXIT_SOLVER) from None
    names = output_names(model.branch_count)
    if args.json:
        print(json.dumps({n: float(values[n]) for n in names}, indent=2))
    else:
        print(static_table(values, names, model))
    return 0


def _check_output_path(option: str, path: Path) -> None:
    """Refuse an output path before a long run rather than after it."""
    folder = path.parent
    if not folder.is_dir():
        raise CliError(f"{option} {path}: folder '{folder}' does not exist")
    if path.is_dir():
        raise CliError(f"{option} {path}: is a folder, expected a file name")


def _write(path: Path, write: Callable[[], None]) -> None:
    try:
        write()
    except OSError as exc:
        raise CliError(f"cannot write '{path}': {exc.strerror or exc}") from None


def summary_table(time: np.ndarray, outputs: Mapping[str, np.ndarray],
                  names: Sequence[str]) -> str:
    """Min, max and final value of every output over the run, one row per output."""
    t = np.asarray(time)
    lines = [f"{len(t)} samples, t = {t[0]:g} .. {t[-1]:g} s",
             f"{'output':<16} {'unit':<4} {'min':>14} {'max':>14} {'final':>14}"]
    for name in names:
        v = np.asarray(outputs[name], dtype=float)
        lines.append(f"{name:<16} {output_unit(name):<4} {v.min():>14.6g} "
                     f"{v.max():>14.6g} {v[-1]:>14.6g}")
    return "\n".join(lines)


def static_table(values: Mapping[str, float], names: Sequence[str],
                 model: IsolatorModel) -> str:
    """The static equilibrium as readable groups: platform pose, branches, base force."""
    g = model.gravity.g if model.gravity.enabled else 0.0
    lines = [f"Static equilibrium (gravity {g:g} m/s^2, base at its reference pose)"]
    groups = [("Platform pose (centre of mass, inertial frame)", "platform_"),
              ("Branches: motor stroke (elongation +) and force (tension +)", "branch"),
              ("Force of the lower hinges on the base", "base_force_")]
    for title, prefix in groups:
        lines += ["", title]
        # + 0.0 turns a -0.0 from cancelling terms into a plain 0
        lines += [f"  {n:<16} {float(values[n]) + 0.0:>14.7g} {output_unit(n)}"
                  for n in names if n.startswith(prefix)]
    return "\n".join(lines)


def _one_line(message: str) -> str:
    """Messages from tomllib or the OS may span lines; the contract is one line."""
    return " ".join(message.split())


def _fail(message: str, status: int) -> int:
    print(f"{PROG}: error: {_one_line(message)}", file=sys.stderr)
    return status


def main(argv: list[str] | None = None) -> int:
    """Run the command line with argv (sys.argv[1:] when None); return the exit status."""
    try:
        args = build_parser().parse_args(argv)
        return int(args.handler(args))
    except SystemExit as exc:  # --help and --version print and ask to exit
        return exc.code if isinstance(exc.code, int) else 0
    except CliError as exc:
        return _fail(str(exc), exc.status)
    except ModelError as exc:
        return _fail(str(exc), EXIT_USAGE)
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
    except BrokenPipeError:  # the reader went away (`... | head`): no traceback
        _silence_stdout()
        return 141


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # a stdout without a file descriptor (tests)
        pass
