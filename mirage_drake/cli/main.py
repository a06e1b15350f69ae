"""The ``mirage`` command line: one subcommand per job (``mirage --help`` lists them, the README
documents each).

This module is the parser: every command's name and one-line help, in the order ``mirage
--help`` lists them, and the help format they share. Each command's flags and code are in its
group's module (``simulation.py``, ``teleop.py``, ``data.py``, ``study.py``, ``calibrate.py``,
``emulate.py``, ``analyze.py``, ``mmipn.py``)."""

from __future__ import annotations

import argparse
import sys

from mirage_drake.cli import analyze as analyze_cli
from mirage_drake.cli import data, simulation, study, teleop
from mirage_drake.cli import emulate as emulate_cli
from mirage_drake.cli.calibrate import add_calibrate_parser
from mirage_drake.cli.mmipn import add_ablation_parser, add_evaluate_parser, add_train_parser
from mirage_drake.core.errors import MirageError
from mirage_drake.core.interrupts import InstallCtrlC
from mirage_drake.network.client import add_vr_client_parser


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """One line per command in ``mirage --help``; every flag's help ends with its default
    (unless it says it already, or there is none)."""

    def __init__(self, prog):
        super().__init__(prog, max_help_position=24, width=max(100, _TerminalWidth()))

    def add_argument(self, action):
        super().add_argument(action)
        # Room for the longest command name (emulate-ur) beside its help, on one line.
        self._action_max_length = max(self._action_max_length, 16)

    def _get_help_string(self, action):
        text = action.help or ""
        if ("default" in text or not action.option_strings or action.required
                or action.default in (None, False, True, argparse.SUPPRESS)):
            return text
        return f"{text} (default: %(default)s)"


def _TerminalWidth() -> int:
    import shutil

    return shutil.get_terminal_size((100, 24)).columns


class _Parser(argparse.ArgumentParser):
    """Every parser of the command line, subcommands included, formats help the same way."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)


DESCRIPTION = """MIRAGE shared-control teleoperation on Drake: the simulated task, a headset or the
browser driving the robot, MMIPN, the 2x2 study, and the same diagram on a real UR5e.
`mirage COMMAND --help` gives a command's flags; the README documents each command."""


def _add_command(commands, name: str, help: str, add_arguments, run) -> None:
    """``mirage NAME``: its flags from ``add_arguments(parser)``, run by ``run(args)``."""
    command = commands.add_parser(name, help=help)
    add_arguments(command)
    command.set_defaults(run=run)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mirage", description=DESCRIPTION)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                     parser_class=_Parser, title="commands")

    _add_command(commands, "demo", "hold the start pose, then grasp and lift a cube",
                 simulation.add_demo_arguments, simulation.run_demo)
    _add_command(commands, "view", "show the station in Meshcat, holding its pose",
                 simulation.add_view_arguments, simulation.run_view)
    _add_command(commands, "teleop", "drive the robot from the Meshcat page",
                 teleop.add_teleop_arguments, teleop.run_teleop)
    _add_command(commands, "hardware",
                 "run the teleoperation diagram on a real UR5e (or mirage emulate-ur)",
                 teleop.add_hardware_arguments, teleop.run_hardware)
    _add_command(commands, "diagram",
                 "draw the teleop diagram (Graphviz .dot, or .svg/.png/.pdf with dot)",
                 simulation.add_diagram_arguments, simulation.run_diagram)

    _add_command(commands, "emulate-ur",
                 "a UR controller emulator on loopback, for dry runs and tests",
                 emulate_cli.add_arguments, emulate_cli.run)

    add_calibrate_parser(commands)

    _add_command(commands, "sim", "run the tele-grasping task with a simulated operator",
                 simulation.add_sim_arguments, simulation.run_sim)
    _add_command(commands, "metrics", "the task metrics of a recording",
                 simulation.add_metrics_arguments, simulation.run_metrics)
    _add_command(commands, "recover",
                 "rewrite a cut (killed) recording with its index, summary and footer",
                 simulation.add_recover_arguments, simulation.run_recover)
    _add_command(commands, "export",
                 "recordings as a LeRobot dataset (v3.0), one episode per grasp attempt",
                 data.add_export_arguments, data.run_export)
    _add_command(commands, "dataset", "MMIPN samples from the simulated operator",
                 data.add_dataset_arguments, data.run_dataset)
    _add_command(commands, "study", "the paper's 2x2 study with simulated participants",
                 study.add_study_arguments, study.run_study)
    _add_command(commands, "sweep",
                 "one choice at several values: a small study each, one table of effects",
                 study.add_sweep_arguments, study.run_sweep)

    _add_command(commands, "analyze",
                 "the paper's statistics, box plots and report for a study table",
                 analyze_cli.add_arguments, analyze_cli.run)

    add_train_parser(commands)
    add_ablation_parser(commands)
    add_evaluate_parser(commands)
    add_vr_client_parser(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    if argv is None:  # Run as the program (not called by a test or a script with its argv).
        InstallCtrlC()  # Once: stop at the next safe point; twice: exit at once.
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except MirageError as e:
        print(f"mirage: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: the command stopped where it was, no traceback.
        print("mirage: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
