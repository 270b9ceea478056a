"""The `phri` command line: one sub-command per job, each in the module that owns the job.

Sub-command modules are imported only when chosen, so `phri check` does not pay for pygame or cvxpy.
Each module defines ``add_arguments(parser)`` and ``run(args) -> int``. Exit status: 0 success,
1 a run that ended with a fault, 2 a user error (one line on stderr naming the file/field, no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import NoReturn

from experiment import __version__
from experiment.errors import UserError

COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("experiment.protocol.cmd_run", "run a protocol for one participant (experimenter console)"),
    "pilot": ("experiment.protocol.cmd_pilot", "run a whole study headless with simulated participants"),
    "replay": ("experiment.protocol.cmd_replay", "re-drive a recorded session through a changed controller"),
    "export-bids": ("experiment.protocol.cmd_export_bids", "convert a study tree of an earlier version to BIDS"),
    "check": ("experiment.protocol.cmd_check", "validate a protocol and print a participant's run sheet"),
    "simulate": ("experiment.control.simulate", "closed-loop simulation of a scenario (paper Sec. IV)"),
    "identify": ("analysis.cmd_identify", "Experiment 1: derive force/velocity/acceleration limits"),
    "analyze": ("analysis.cmd_analyze", "Experiment 2: RM-ANOVA, Table II, figures"),
    "population": ("analysis.cmd_population", "Experiment 2: a simulated population's means and effect sizes"),
    "power": ("analysis.cmd_power", "Experiment 2: simulated power and the n needed per contrast (fast path)"),
    "demo": ("analysis.cmd_demo", "the whole study headless: Exp 1 pilot, identify, Exp 2 pilot, analyze"),
    "bench": ("experiment.bench.cmd_bench", "benchmarks: controller latency, real-time loop"),
}


class OneLineParser(argparse.ArgumentParser):
    """argparse with the platform's error contract: one line on stderr (no usage block), exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _top_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="phri",
        description="pHRI perceived-safety platform",
        epilog="commands:\n" + "\n".join(f"  {k:<10} {v[1]}" for k, v in COMMANDS.items()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"phri {__version__}")
    p.add_argument("command", choices=sorted(COMMANDS), metavar="COMMAND")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    top = _top_parser()
    if not argv or argv[0] in ("-h", "--help", "--version"):
        top.parse_args(argv or ["--help"])
        return 0
    name = argv[0]
    if name not in COMMANDS:
        top.parse_args([name])  # prints the choices and exits 2
    module_name, help_text = COMMANDS[name]
    module = importlib.import_module(module_name)
    parser = OneLineParser(prog=f"phri {name}", description=help_text)
    module.add_arguments(parser)
    args = parser.parse_args(argv[1:])
    try:
        return int(module.run(args) or 0)
    except UserError as exc:
        print(f"phri {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"phri {name}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `phri check ... | head`: the reader left; not an error of ours, no traceback
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the interpreter's final flush must not fail
        return 0


if __name__ == "__main__":
    sys.exit(main())
