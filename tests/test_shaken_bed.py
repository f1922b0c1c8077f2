"""The benchmarks' shaken 3D bed (issue 11): geometry, drive, and captured moments that
continue the run they came from."""
import json

import numpy as np
import pytest

from granular.bench.step import (BedCapture, _capture, _read_capture, _write_capture,
                            SHAKEN_BED_SETTLE, shaken_bed_simulation)
from granular.scene.presets import shaken_bed


def _overlap(position, radius):
    d = np.linalg.norm(position[:, None] - position[None], axis=2) - radius[:, None] - radius
    np.fill_diagonal(d, np.inf)
    return -d.min()


@pytest.mark.parametrize("n, width", [(1000, 0.04), (4000, 0.08)])
def test_bed_is_ten_diameters_wide_per_thousand_and_starts_without_overlap(n, width):
    model, state = shaken_bed(n).build()
    assert model.body_count == n + 1
    intruder = int(np.argmax(model.radius))
    assert model.radius[intruder] == 0.006 and state.position[intruder, 2] == 0.006
    small = np.delete(model.radius, intruder)
    assert 0.0018 <= small.min() and small.max() <= 0.002
    assert np.allclose(model.walls.point.max(axis=0)[:2], width)
    r = model.radius[:, None]
    assert np.all(state.position - r >= 0) and np.all(state.position[:, :2] + r <= width)
    if n == 1000:
        assert _overlap(state.position, model.radius) < 0
    # the bed is about nine small diameters deep at every count
    assert 0.045 < np.max(state.position[:, 2]) < 0.055


def test_box_rests_while_settling_then_shakes_two_millimetres_at_15_hz():
    walls = shaken_bed(1000).build()[0].walls
    floor = int(np.argmax(walls.normal[:, 2]))
    assert walls.points_at(SHAKEN_BED_SETTLE - 0.01)[floor, 2] == 0.0
    quarter = SHAKEN_BED_SETTLE + 1.0 / (4 * 15.0)
    assert walls.points_at(quarter)[floor, 2] == pytest.approx(0.002)


def test_too_narrow_a_bed_is_refused():
    with pytest.raises(ValueError, match="too narrow for the intruder"):
        shaken_bed(40)


def test_a_captured_moment_continues_the_run_it_came_from(tmp_path):
    # the captures' own overlap recovery (capture_shaken_bed: eq. 16 as it is)
    sim = shaken_bed_simulation(250, "dual", tolerance=1e-2, overlap_recovery=1.0)
    sim.run(12)
    capture = _capture(sim, 250, 0, "resting")
    _write_capture(tmp_path / "c.npz", dict(resting=capture, shaken=capture), "test")
    back = _read_capture(tmp_path / "c.npz")["resting"]
    assert isinstance(back, BedCapture) and back.step_count == 12
    assert np.array_equal(back.state.position, sim.state.position)
    qp, warm_x, warm_impulse = back.problem()
    # the original run's next step poses the same problem with the same warm start
    seen = {}
    solve = sim.solver.solve

    def recording(qp, warm_x, warm_impulse):
        seen.update(lower=qp.lower.copy(), q=qp.q.copy(), warm_impulse=warm_impulse.copy())
        return solve(qp, warm_x, warm_impulse)

    sim.solver.solve = recording
    sim.step()
    assert qp.cone == "exact" and qp.n_rows == seen["lower"].size
    assert np.array_equal(qp.lower, seen["lower"]) and np.array_equal(qp.q, seen["q"])
    assert np.array_equal(warm_impulse, seen["warm_impulse"])
    assert np.count_nonzero(warm_impulse) > 0


def test_bench_step_on_the_bed_reports_phases_iterations_and_the_floor(tmp_path, capsys):
    from granular.bench.step import SHAKEN_BED_VERSION
    from granular.cli import main
    sim = shaken_bed_simulation(250, "dual", tolerance=1e-2)
    sim.run(3)
    resting = _capture(sim, 250, 0, "resting")
    sim.run(3)
    _write_capture(tmp_path / f"shaken_bed_v{SHAKEN_BED_VERSION}_n250_seed0.npz",
                   dict(resting=resting, shaken=_capture(sim, 250, 0, "shaken")), "test")
    assert main(["bench", "step", "--n", "250", "--steps", "2", "--solver", "dual,none",
                 "--tolerance", "1e-2", "--max-iterations", "3", "--cache-dir", str(tmp_path),
                 "--json"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["solver"], r["phase"]) for r in lines] == [
        ("dual", "resting"), ("dual", "shaken"), ("none", "resting"), ("none", "shaken")]
    for r in lines:
        assert r["contacts"] > 250 and r["rows"] == pytest.approx(3 * r["contacts"], abs=3)
        assert r["ms_neighbor"] > 0 and r["ms_assembly"] > 0 and r["peak_rss_mb"] > 0
        assert r["floor_ns_per_contact_update"] > 0 and r["buffer_bytes_per_contact"] > 0
    # three iterations cannot reach 1e-2 on a falling bed: the cap is reported, not hidden
    dual = lines[:2]
    assert sum(r["max_iteration_steps"] for r in dual) > 0
    assert all(r["unsolved_steps"] == r["max_iteration_steps"] for r in dual)


def test_bench_step_takes_the_capture_of_the_seed_it_is_given(tmp_path, capsys):
    """--seed N: the bed of that packing (its own capture), reported with its seed."""
    from granular.bench.step import SHAKEN_BED_VERSION
    from granular.cli import main
    sim = shaken_bed_simulation(250, "dual", tolerance=1e-2, seed=1)
    sim.run(3)
    resting = _capture(sim, 250, 1, "resting")
    _write_capture(tmp_path / f"shaken_bed_v{SHAKEN_BED_VERSION}_n250_seed1.npz",
                   dict(resting=resting, shaken=resting), "test")
    assert main(["bench", "step", "--n", "250", "--steps", "1", "--scene", "resting",
                 "--seed", "1", "--tolerance", "1e-2", "--cache-dir", str(tmp_path),
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["seed"] == 1 and result["t"] == pytest.approx(resting.state.time)


def test_tiled_bed_carries_each_tiles_warm_start_and_drops_inner_walls():
    from granular.bench.step import BED_WALLS, tile_capture
    sim = shaken_bed_simulation(250, "dual", tolerance=1e-2)
    sim.run(8)
    base = _capture(sim, 250, 0, "resting")
    tiled = tile_capture(base, 2)
    n0, n = 251, 4 * 251
    assert tiled.spheres == 1000 and tiled.state.position.shape == (n, 3)
    width = 0.02
    last = tiled.state.position[3 * n0:]
    assert np.allclose(last, base.state.position + [width, width, 0.0])
    assert np.all(np.diff(tiled.warm_keys) > 0)
    a, rest = np.divmod(base.warm_keys, n0 + BED_WALLS)
    pairs = rest < n0
    walls = rest - n0
    # every tile keeps its pairs; of the side walls each wall survives in two of four tiles
    expected = 4 * pairs.sum() + 4 * np.sum(walls == 4) + 2 * np.sum(~pairs & (walls < 4))
    assert tiled.warm_keys.size == expected
    shift = 3 * n0
    key = (a[pairs][0] + shift) * (n + BED_WALLS) + rest[pairs][0] + shift
    k = int(np.searchsorted(tiled.warm_keys, key))
    c = int(np.flatnonzero(pairs)[0])
    assert tiled.warm_keys[k] == key
    rows = slice(*tiled.warm_row_start[k:k + 2])
    assert np.array_equal(tiled.warm_impulse[rows],
                          base.warm_impulse[slice(*base.warm_row_start[c:c + 2])])
    qp, _, warm_impulse = tiled.problem()
    assert qp.n_rows > 3 * 4 * pairs.sum() and np.count_nonzero(warm_impulse) > 0
