"""Command line. Each command group lives in the module that owns it and adds itself here
through a `register(subparsers)` function; this file only wires them together, and it is the
one place that wires the runs to their pictures (postprocess): granular itself never imports
postprocess."""
from __future__ import annotations

import argparse
import sys

from . import bench, config, driver, peers, postprocess_cli
from .errors import UserError
from .paper import cli as paper
from .parallel import sweep
from .parallel.run import launched_rank

# modules with a `register(subparsers)`: top-level commands
COMMAND_MODULES = [driver, config, paper, postprocess_cli, sweep, peers]
# modules with a `register_bench(subparsers)`: `granular bench <what>`
BENCH_MODULES = [bench]


DESCRIPTION = """\
Granular dynamics of 2D disks and 3D spheres by Anitescu's optimization-based time stepping:
one convex QP per step, no contact stiffness.

  granular run configs/brazil_nut_2d.yaml --out runs/brazil_nut_2d   a scene into a run directory
  granular plot runs/brazil_nut_2d                                   its plots again
  granular config-reference                                          every config key

`granular COMMAND --help` explains a command and its options."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Every option's help ends with its default, unless the text already names it or there
    is none worth showing (a flag, an unset value, an empty list)."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if not action.option_strings or "default" in text or default is None or \
                isinstance(default, bool) or default is argparse.SUPPRESS or default in ([], ""):
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose subcommands share the help formatter."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)


class Pictures:
    """What the commands draw their pictures with (postprocess), handed to every command as
    args.pictures."""

    @staticmethod
    def run(out):
        from postprocess import plot_summary
        return plot_summary(out)

    @staticmethod
    def comparison(runs, out, config):
        from postprocess.plots import plot_comparison
        return plot_comparison(runs, out, config)

    @staticmethod
    def realisations(groups, out, config):
        from postprocess.plots import plot_realisations
        return plot_realisations(groups, out, config)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="granular", description=DESCRIPTION)
    parser.set_defaults(pictures=Pictures)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.register(sub)
    bench_parser = sub.add_parser("bench", help="benchmarks: time per step and per phase, "
                                                 "solver accuracy, FCLIB problems",
                                  description="Benchmarks: each prints its measurements "
                                              "(nothing is asserted).")
    bench_sub = bench_parser.add_subparsers(dest="what", required=True, metavar="BENCHMARK")
    for module in BENCH_MODULES:
        module.register_bench(bench_sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        status = args.func(args)      # a command may return its exit status
    except driver.RunInterrupted as error:
        return _report(error, 130)
    except driver.SimulationError as error:   # a failed step: checkpoint written, one line
        return _report(error, 1)
    except (UserError, ValueError, OSError) as error:
        return _report(error, 2)
    except KeyboardInterrupt:
        return _report("interrupted", 130)
    return status if isinstance(status, int) else 0


def _report(error, status: int) -> int:
    """The error's one line, on rank 0 only of a run over MPI ranks: every rank raises it."""
    if launched_rank() == 0:
        print(f"granular: {error}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
