"""`granular plot DIR` and `granular render DIR`: post-processing of a run directory (the
work is in the top-level `postprocess` package; it reads DIR/trajectory.h5 only)."""
from __future__ import annotations

from pathlib import Path

from .errors import UserError


def _run_dir(text: str) -> Path:
    path = Path(text)
    if not (path / "trajectory.h5").exists() and not (path.is_file() and path.suffix == ".h5"):
        raise UserError(f"{text}: not a run directory (no trajectory.h5 in it)")
    return path


def _frames(text: str) -> list[int]:
    try:
        return [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        import argparse
        raise argparse.ArgumentTypeError(
            f"--frames wants comma-separated frame numbers such as 0,-1; got {text!r}")


def register(sub) -> None:
    p = sub.add_parser("plot", help="PNG plots of a run: intruder height, segregation, "
                                    "packing, kinetic energy (into DIR/plots/)")
    p.add_argument("dir", help="run directory (holds trajectory.h5)")
    p.add_argument("--quantile", type=float, default=0.9,
                   help="bed height = this quantile of the body heights")
    p.set_defaults(func=_plot)

    r = sub.add_parser("render", help="pictures of frames and a GIF of a run (into "
                                      "DIR/render/)")
    r.add_argument("dir", help="run directory (holds trajectory.h5)")
    r.add_argument("--frames", type=_frames, default=[0, -1],
                   help="comma-separated frame numbers, negative from the end (default: 0,-1)")
    r.add_argument("--gif", action="store_true", help="also write DIR/render/run.gif")
    r.add_argument("--gif-frames", type=int, default=80,
                   help="at most this many evenly spaced frames in the GIF")
    r.add_argument("--backend", choices=["auto", "pyvista", "matplotlib"], default="auto",
                   help="pyvista off screen (the viz extra), or matplotlib; auto: pyvista when it "
                        "is installed and can render")
    r.set_defaults(func=_render)


def _plot(args) -> None:
    from postprocess import plot_summary

    for path in plot_summary(_run_dir(args.dir), quantile=args.quantile):
        print(f"wrote {path}")


def _render(args) -> None:
    from postprocess.render import render

    if args.gif_frames < 1:
        raise ValueError(f"--gif-frames must be >= 1, got {args.gif_frames}")
    paths, backend, fallback_reason = render(_run_dir(args.dir), frames=args.frames, gif=args.gif,
                            backend=args.backend, gif_frames=args.gif_frames)
    for path in paths:
        print(f"wrote {path}")
    print(f"(drawn with {backend}" + (f": {fallback_reason})" if fallback_reason else ")"))
