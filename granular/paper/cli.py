"""`granular paper table1|table2`: the paper's sec. 10.1 comparison of the QP scheme (eq. 16)
with the LCP scheme (Stewart-Trinkle / Anitescu-Potra), Tables 1-2 and Figures 2-6."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from .examples import (EPSILON, EXAMPLES, PAPER_TABLE1, PAPER_TABLE2, compare, run_example)

TABLES = {
    # table: (converging example, its paper column, initial-contact companion, figures)
    "table1": ("particle", PAPER_TABLE1, "particle_contact", 6e-4),
    "table2": ("bar", PAPER_TABLE2, "bar_contact", 2e-4),
}
FIGURE_STEP = 1e-3  # the paper's Fig. 3 compares the schemes at h = 0.001


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _bar_snapshots(ax, run, system, count=14, **style):
    q = run["q"]
    for i in np.linspace(0, len(q) - 1, count).astype(int):
        ends = system.point_positions(q[i])
        ax.plot(ends[:, 0], ends[:, 1], **style)


_RUNS: dict = {}


def _runs(example, step_size):
    """Both schemes' runs of `example` at `step_size`, computed once per process."""
    key = (example.name, step_size)
    if key not in _RUNS:
        _RUNS[key] = (run_example(example, "lcp", step_size),
                      run_example(example, "qp", step_size))
    return _RUNS[key]


def _finish(fig, ax, xlabel, ylabel, title, path: Path) -> Path:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def figure_trajectory(example, path: Path, step_size: float = FIGURE_STEP) -> Path:
    """Fig. 2 / 4 / 5: the trajectory (LCP scheme; the QP's dashed beside it)."""
    plt = _plt()
    lcp, qp = _runs(example, step_size)
    fig, ax = plt.subplots(figsize=(7, 4))
    if example.tip is None:
        ax.plot(lcp["q"][:, 0], lcp["q"][:, 1], "b-", label="LCP")
        ax.plot(qp["q"][:, 0], qp["q"][:, 1], "r--", label="QP")
    else:
        _bar_snapshots(ax, lcp, lcp["system"], color="b", linewidth=1.2, linestyle="-")
        _bar_snapshots(ax, qp, qp["system"], color="r", linewidth=0.8, linestyle="--")
        ax.plot(lcp["q"][:, 0], lcp["q"][:, 1], "b:", linewidth=0.8, label="LCP: bar, centre path")
        ax.plot([], [], "r--", label="QP")
        ax.set_aspect("equal")
    ax.axhline(0.0, color="k", linewidth=1)
    return _finish(fig, ax, "x [m]", "y [m]", f"{example.title}\nh = {step_size:g} s", path)


def figure_tip_height(example, path: Path, step_size: float = FIGURE_STEP) -> Path:
    """Fig. 3 / 6: y of the point initially in contact, LCP vs QP."""
    plt = _plt()
    lcp, qp = _runs(example, step_size)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(lcp["time"], lcp["tip_y"], "b-", label="LCP")
    ax.plot(qp["time"], qp["tip_y"], "r--", label="QP")
    return _finish(fig, ax, "t [s]", "y of the point in contact [m]",
                   f"{example.title}\nh = {step_size:g} s", path)


def _halving_factor(values, first=3):
    """Geometric-mean decrease of a table column per halving of h over k = first..end
    (k < first: the coarse steps, where the landing is resolved by a few steps only)."""
    first = min(first, len(values) - 1)
    if len(values) - 1 - first < 1:
        return None
    return float((values[first] / values[-1]) ** (1.0 / (len(values) - 1 - first)))


def run_table(table: str, k_max: int = 7, out: Path | None = None, figures: bool = True) -> dict:
    name, paper, contact_name, paper_ratio = TABLES[table]
    example, contact = EXAMPLES[name], EXAMPLES[contact_name]
    ks = list(range(k_max + 1))
    start = time.perf_counter()
    rows = compare(example, ks)
    for row in rows:
        row["paper"] = paper[row["k"]] if row["k"] < len(paper) else None
    contact_rows = compare(contact, ks)
    result = dict(table=table, example=name, epsilon=EPSILON, horizon=example.horizon,
                  choices=example.choices, rows=rows,
                  ratio=rows[-1]["scaled_difference"] / rows[0]["scaled_difference"],
                  paper_ratio=paper[min(k_max, 7)] / paper[0], k_max=k_max,
                  halving_factor=_halving_factor([r["scaled_difference"] for r in rows]),
                  paper_halving_factor=_halving_factor(paper[:k_max + 1]),
                  initial_contact=dict(example=contact_name, horizon=contact.horizon,
                                       choices=contact.choices,
                                       rows=[dict(k=r["k"], step_size=r["step_size"],
                                                  max_tip_difference=r["max_tip_difference"],
                                                  scaled_difference=r["scaled_difference"])
                                             for r in contact_rows]))
    if figures and out is not None:
        out.mkdir(parents=True, exist_ok=True)
        if table == "table1":
            files = [figure_trajectory(example, out / "fig2_particle_trajectory.png"),
                     figure_tip_height(contact, out / "fig3_particle_contact_y.png")]
        else:
            files = [figure_trajectory(example, out / "fig4_bar_trajectory.png"),
                     figure_trajectory(contact, out / "fig5_bar_contact_trajectory.png"),
                     figure_tip_height(contact, out / "fig6_bar_contact_tip_y.png")]
        result["figures"] = [str(f) for f in files]
    result["wall_seconds"] = time.perf_counter() - start
    return result


def format_table(result: dict) -> str:
    ex = EXAMPLES[result["example"]]
    lines = [f"{ex.title}", f"QP scheme (eq. 16, OSQP) vs LCP scheme (Stewart-Trinkle / "
             f"Anitescu-Potra, Lemke); eps = {result['epsilon']:g}, horizon "
             f"{result['horizon']:g} s", "choices where the paper is silent:"]
    lines += [f"  - {c}" for c in result["choices"]]
    lines += ["", f"{'k':>2} {'h':>11} {'steps':>6} {'||dy||_2/2^k':>14} {'paper':>14} "
              f"{'max|dy|':>11}"]
    for r in result["rows"]:
        paper = f"{r['paper']:14.7e}" if r["paper"] is not None else f"{'':14}"
        lines.append(f"{r['k']:>2} {r['step_size']:11.8f} {r['steps']:6d} "
                     f"{r['scaled_difference']:14.7e} {paper} {r['max_difference']:11.3e}")
    k = result["k_max"]
    lines.append(f"ratio k={k}/k=0: ours {result['ratio']:.2e}, paper {result['paper_ratio']:.2e}")
    if result["halving_factor"] is not None:
        lines.append(f"decrease per halving of h over k = 3..{k}: ours "
                     f"{result['halving_factor']:.2f}, paper {result['paper_halving_factor']:.2f}"
                     f" (2^1.5 = 2.83 for a pointwise difference O(h): it halves, the sample count "
                     f"doubles (x sqrt 2 in the 2-norm) and 1/2^k halves it)")
    if result["table"] == "table2":
        lines.append("  why our ratio differs: the paper's k = 0 entry, 1.57, means its h = 0.1 "
                     "runs differ by O(1) over its (unstated) horizon and data; ours differ by "
                     "0.08 at most at h = 0.1, so with k = 7 entries of the same order our ratio "
                     "is larger. The ratio mostly measures the coarsest run; the decrease per "
                     "halving at small h is the part that reproduces.")
    ic = result["initial_contact"]
    cex = EXAMPLES[ic["example"]]
    lines += ["", f"{cex.title}: the difference does NOT vanish as h -> 0",
              f"{'k':>2} {'h':>11} {'max|y_QP - y_LCP| of the point in contact':>44}"]
    for r in ic["rows"]:
        lines.append(f"{r['k']:>2} {r['step_size']:11.8f} {r['max_tip_difference']:44.4e}")
    lines.append("  (zero gap and sliding at t = 0: the QP's rows Phi/h + (n +- mu t)^T v >= 0 "
                 "give v_n >= mu |v_t| on the first step, a launch the LCP does not have; "
                 "see docs/paper.md)")
    for f in result.get("figures", []):
        lines.append(f"wrote {f}")
    return "\n".join(lines)


def run_config_example(config: dict, out: Path, quiet: bool = False) -> Path:
    """`granular run configs/paper_<example>.yaml`: both schemes on one example at
    run.step_size over run.duration; pictures and summary.json into `out`."""
    import dataclasses

    example = dataclasses.replace(EXAMPLES[config["paper"]["example"]],
                                  horizon=config["run"]["duration"])
    h = config["run"]["step_size"]
    pictures = [figure_trajectory(example, out / "trajectory.png", h),
                figure_tip_height(example, out / "tip_height.png", h)]
    lcp, qp = _runs(example, h)
    summary = dict(example=example.name, title=example.title, step_size=h,
                   horizon=example.horizon, steps=qp["steps"], choices=example.choices,
                   max_height_difference=float(np.max(np.abs(qp["tip_y"] - lcp["tip_y"]))),
                   qp_unsolved_steps=int(sum(not i.solved for i in qp["info"])),
                   pictures=[str(p) for p in pictures])
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if not quiet:
        print(f"{example.title}: max |y_QP - y_LCP| = {summary['max_height_difference']:.3g} m "
              f"at h = {h:g} s; pictures: {', '.join(summary['pictures'])}", file=sys.stderr)
    return out


def register(sub) -> None:
    p = sub.add_parser("paper", help="reproduce the paper's sec. 10.1 (Tables 1-2, Figs 2-6)")
    paper_sub = p.add_subparsers(dest="what", required=True)
    for table, text in (("table1", "particle (examples 1-2), Table 1, Figs 2-3"),
                        ("table2", "bar (examples 3-4), Table 2, Figs 4-6")):
        q = paper_sub.add_parser(table, help=text)
        q.add_argument("--out", help="directory for the PNG figures (default runs/paper)")
        q.add_argument("--k-max", type=int, default=7, help="step sizes h = 0.1/2^k for k = 0..K")
        q.add_argument("--no-figures", action="store_true", help="tables only")
        q.add_argument("--json", action="store_true", help="print the result as one JSON object")
        q.set_defaults(func=_main, table=table)


def _main(args) -> None:
    if not 0 <= args.k_max <= 10:
        raise ValueError(f"--k-max must be in 0..10, got {args.k_max}")
    out = Path(args.out or "runs/paper")
    result = run_table(args.table, args.k_max, out, figures=not args.no_figures)
    if args.json:
        print(json.dumps(result))
    else:
        print(format_table(result))
