"""Where a first run's numba compile time goes: each kernel's compile seconds (its own, and
with the library code it needed charged to it), printed after the command has run.

    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=. python3 scripts/profile_compile.py \
        run configs/brazil_nut_2d.yaml --out /tmp/brazil_nut_2d

Arguments are those of `granular`; an empty NUMBA_CACHE_DIR makes it a first run.
"""
import collections
import sys
import time
from pathlib import Path

from numba.core import event

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

stack = []                               # [name, start, seconds of nested compiles]
charged = collections.Counter()          # granular kernel -> its compile seconds


class CompileTimes(event.Listener):
    def on_start(self, ev):
        function = ev.data["dispatcher"].py_func
        stack.append([f"{function.__module__}.{function.__name__}", time.perf_counter(), 0.0])

    def on_end(self, ev):
        name, start, nested = stack.pop()
        seconds = time.perf_counter() - start
        if stack:
            stack[-1][2] += seconds
        owner = name if name.startswith("granular") else next(
            (frame[0] for frame in reversed(stack) if frame[0].startswith("granular")), name)
        charged[owner] += seconds - nested


def main():
    event.register("numba:compile", CompileTimes())
    from granular import cli
    started = time.perf_counter()
    code = cli.main(sys.argv[1:])
    print(f"wall {time.perf_counter() - started:.1f} s, compiling {sum(charged.values()):.2f} s",
          file=sys.stderr)
    for name, seconds in charged.most_common():
        print(f"  {seconds:6.2f} s  {name}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
