"""Command line. Each command group lives in the module that owns it and adds itself here
through a `register(subparsers)` function; this file only wires them together, and it is the
one place that wires the runs to their pictures (postprocess): granular itself never imports
postprocess."""
from __future__ import annotations

import argparse
import sys

from . import bench, config, driver, paper, peers, postprocess_cli
from .errors import UserError
from .parallel import sweep

# modules with a `register(subparsers)`: top-level commands
COMMAND_MODULES = [driver, config, paper, postprocess_cli, sweep, peers]
# modules with a `register_bench(subparsers)`: `granular bench <what>`
BENCH_MODULES = [bench]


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="granular", description=__doc__)
    parser.set_defaults(pictures=Pictures)
    sub = parser.add_subparsers(dest="command", required=True)
    for module in COMMAND_MODULES:
        module.register(sub)
    bench_parser = sub.add_parser("bench", help="benchmarks (printed, not asserted)")
    bench_sub = bench_parser.add_subparsers(dest="what", required=True)
    for module in BENCH_MODULES:
        module.register_bench(bench_sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except driver.RunInterrupted as error:
        print(f"granular: {error}", file=sys.stderr)
        return 130
    except driver.SimulationError as error:   # a failed step: checkpoint written, one line
        print(f"granular: {error}", file=sys.stderr)
        return 1
    except (UserError, ValueError, OSError) as error:
        print(f"granular: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("granular: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
