"""The solver benchmarks run end to end at toy size (timings are printed, never asserted)."""
import csv

import pytest

from granular.bench import STEP_SOLVERS, step_benchmark
from granular.bench.solvers import accuracy_study
from granular.cli import main


@pytest.mark.parametrize("solver, cone", [("dual", "polyhedral"), ("dual", "exact"),
                                          ("clarabel", "exact"), ("osqp", "polyhedral")])
def test_step_benchmark_covers_every_solver(solver, cone):
    assert solver in STEP_SOLVERS
    result = step_benchmark(dim=3, n=27, steps=2, settle_steps=1, solver=solver, cone=cone)
    assert result["all_solved"] and result["solver"] == solver and result["cone"] == cone
    assert result["ms_solve"] > 0


def test_bench_step_cli_accepts_dual(capsys):
    assert main(["bench", "step", "--scene", "pile", "--solver", "dual", "--cone", "exact",
                 "--n", "27", "--steps", "1", "--settle-steps", "1", "--json"]) == 0
    assert '"solver": "dual"' in capsys.readouterr().out


def test_accuracy_study_writes_csv_and_png(tmp_path):
    rows = accuracy_study(tmp_path, size="quick", tolerances=(1e-2, 1e-6), h_divisors=(1,),
                          reference_divisor=2, log=lambda *_: None)
    with open(tmp_path / "work_precision.csv") as f:
        written = list(csv.DictReader(f))
    assert len(written) == len(rows) > 10
    assert (tmp_path / "work_precision.png").stat().st_size > 10_000
    assert {r["scene"] for r in written} == {"2d", "3d"}
    assert {r["cone"] for r in written if r["scene"] == "3d"} == {"m=4", "m=8", "m=16", "exact"}
    for r in written:
        assert float(r["height_error"]) >= 0 and float(r["seconds"]) > 0
    # a tight tolerance is at least as close to the reference step's residual as a loose one
    tight = [r for r in rows if r["tolerance"] == 1e-6 and r["solver"] == "dual"]
    assert all(r["residual_median"] < 1e-5 for r in tight)


def test_bed_study_converges_to_its_reference_and_reports_caps(tmp_path):
    from granular.bench.solvers import BED_READING, bed_accuracy_study
    rows = bed_accuracy_study(tmp_path, size="quick", tolerances=(1e-1, 1e-4), caps=(2,),
                              families=[("dual", "exact")], reference=("dual", 1e-7),
                              cache_dir=None, log=lambda *_: None)
    loose, tight, capped = rows
    # a tighter tolerance lands nearer the tight reference in what a user reads
    assert tight["energy_error"] < loose["energy_error"]
    assert tight["height_error"] < BED_READING["height_error"]
    assert tight["capped_steps"] == 0 and capped["capped_steps"] == capped["steps"] > 0
    assert sum(r["knee"] for r in rows) == 1
    with open(tmp_path / "bed_work_precision.csv") as f:
        written = list(csv.DictReader(f))
    assert [r["solver"] for r in written] == ["dual"] * 4 and "reference" in written[-1]["cone"]
    assert (tmp_path / "bed_work_precision.png").stat().st_size > 10_000


def test_bed_study_with_rolling_friction_runs_the_rolling_rows_and_names_its_files(tmp_path):
    from granular.bench.solvers import bed_accuracy_study
    from granular.effects.rolling import RollingResistance
    from granular.scene.presets import shaken_bed
    assert RollingResistance.wanted(shaken_bed(250, rolling_friction=2e-4).build()[0])
    assert not RollingResistance.wanted(shaken_bed(250).build()[0])
    rows = bed_accuracy_study(tmp_path, size="quick", tolerances=(1e-1, 1e-3),
                              families=[("dual", "polyhedral")], reference=("dual", 1e-5),
                              cache_dir=None, log=lambda *_: None, rolling=2e-4)
    loose, tight = rows
    assert tight["energy_error"] < loose["energy_error"]
    with open(tmp_path / "bed_rolling_work_precision.csv") as f:
        written = list(csv.DictReader(f))
    assert written[-1]["cone"] == "polyhedral (reference)"
    assert (tmp_path / "bed_rolling_work_precision.png").stat().st_size > 10_000


def test_bed_knee_bounds_each_observable_on_its_own():
    """The knee is the cheapest run with every error within its reading; an observable that
    the tightest run does not read well (the chaotic energy history) is bounded by 1.5x that
    run's error, not by one lucky run's, and that slack does not carry over to the others."""
    from granular.bench.solvers import bed_knees
    def run(tolerance, seconds, packing, energy, penetration=0.0):
        return dict(solver="dual", cone="exact", tolerance=tolerance, max_iterations=None,
                    seconds_per_simulated_second=seconds, packing_error=packing,
                    height_error=0.0, penetration_error=penetration, energy_error=energy)
    # the full-size study's pattern: energy never within 1%, packing within 1e-3 from 1e-3 on
    loose, knee, tight = run(1e-2, 40.0, 1.55e-3, 0.022), run(1e-3, 94.0, 8.8e-5, 0.016), \
        run(1e-4, 225.0, 6.1e-5, 0.026)
    bed_knees([loose, knee, tight])
    assert [r["knee"] for r in (loose, knee, tight)] == [False, True, False]
    # with the packing fraction read well everywhere, the cheapest run within 1.5x of the
    # tightest run's energy error is the knee
    loose["packing_error"] = 5e-4
    bed_knees([loose, knee, tight])
    assert [r["knee"] for r in (loose, knee, tight)] == [True, False, False]
    # one run reading the energy within 1% by the divergence's luck does not make it the knee
    # (the second study of 2026-12-22, fifth session); penetration decides between the rest
    rows = [run(1e-3, 7.5, 2.1e-4, 0.0075, 0.96e-6), run(3e-3, 5.2, 8.2e-5, 0.0107, 3.2e-6),
            run(5e-3, 4.0, 1.7e-4, 0.0115, 5.3e-6), run(1e-4, 21.0, 2.3e-4, 0.0137, 7e-8)]
    bed_knees(rows)
    assert [r["knee"] for r in rows] == [False, True, False, False]
    # a family whose tighter runs stopped at the budget gets no slack: its finished loose run,
    # past the penetration's reading, is no knee; one within every reading is
    stopped = dict(run(1e-3, 300.0, None, None), height_error=None, penetration_error=None)
    loose = run(1e-2, 42.0, 6.5e-4, 0.0124, 2.7e-5)
    bed_knees([loose, stopped])
    assert not loose["knee"] and not stopped["knee"]
    loose["penetration_error"], loose["energy_error"] = 3e-6, 0.009
    bed_knees([loose, stopped])
    assert loose["knee"]
