"""Cell list against the O(N^2) reference."""
import numpy as np
import pytest

from granular.neighbor import CellList, brute_force_pairs


def cell_list_pairs(cell_list, position, eps):
    start, partners = cell_list.update(position, eps)
    first = np.repeat(np.arange(position.shape[0]), np.diff(start))
    return np.stack([first, partners], axis=1)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("eps", [0.0, 0.02, 0.3])
def test_matches_brute_force_polydisperse(dim, eps, rng):
    n = 1500
    box = 12.0 if dim == 2 else 5.0
    position = rng.random((n, dim)) * box
    radius = rng.uniform(0.05, 0.25, n)
    cell_list = CellList(radius, dim)
    pairs = cell_list_pairs(cell_list, position, eps)
    reference = brute_force_pairs(position, radius, eps)
    assert len(reference) > n // 2  # the test would be vacuous without many pairs
    np.testing.assert_array_equal(pairs, reference)


@pytest.mark.parametrize("dim", [2, 3])
def test_large_bodies_do_not_set_the_cell_size(dim, rng):
    """A 10x intruder (and a few mid-size bodies) among small ones: found pairs are exact and
    the grid keeps the small bodies' cell size."""
    n = 3000
    box = 10.0 if dim == 2 else 3.0
    position = rng.random((n, dim)) * box
    radius = np.full(n, 0.05)
    radius[[7, 100, 2500]] = [0.5, 0.3, 0.12]  # 10x, 6x and 2.4x the bed's radius
    eps = 0.01
    cell_list = CellList(radius, dim)
    pairs = cell_list_pairs(cell_list, position, eps)
    np.testing.assert_array_equal(pairs, brute_force_pairs(position, radius, eps))
    assert set(cell_list.large.tolist()) == {7, 100, 2500}
    _, cell, _ = cell_list._grid(position, eps)
    assert cell == pytest.approx(2 * 0.05 + eps)


def test_buffer_grows_on_overflow_and_misses_nothing(rng):
    n, dim = 800, 3
    position = rng.random((n, dim)) * 2.0
    radius = rng.uniform(0.05, 0.1, n)
    cell_list = CellList(radius, dim, pair_capacity=16)
    pairs = cell_list_pairs(cell_list, position, 0.05)
    assert cell_list.overflows >= 1
    np.testing.assert_array_equal(pairs, brute_force_pairs(position, radius, 0.05))
    # steady state: no new growth for the same configuration
    before = cell_list.overflows
    cell_list_pairs(cell_list, position, 0.05)
    assert cell_list.overflows == before


def test_far_flung_body_keeps_grid_bounded_and_exact(rng):
    """One body far away must not blow up the dense grid (cell size grows instead)."""
    n, dim = 500, 3
    position = rng.random((n, dim))
    position[0] = [1e6, 0.0, 0.0]
    radius = np.full(n, 0.03)
    cell_list = CellList(radius, dim)
    pairs = cell_list_pairs(cell_list, position, 0.01)
    np.testing.assert_array_equal(pairs, brute_force_pairs(position, radius, 0.01))
    assert cell_list.cell_start.shape[0] <= 8 * n + 65 + 1


@pytest.mark.parametrize("dim", [2, 3])
def test_per_body_margin_finds_pairs_within_the_grown_reach(dim, rng):
    """With a margin per body (a fast body looks further) the pairs are those of the radii
    grown by their margins; a body whose reach outgrows the threshold is queried."""
    n = 1500
    position = rng.random((n, dim)) * (10.0 if dim == 2 else 4.0)
    radius = rng.uniform(0.05, 0.1, n)
    margin = np.zeros(n)
    fast = rng.choice(n, 30, replace=False)
    margin[fast] = rng.uniform(0.1, 1.0, 30)
    cell_list = CellList(radius, dim)
    pairs = cell_list_pairs_with_margin(cell_list, position, 0.01, margin)
    np.testing.assert_array_equal(pairs, brute_force_pairs(position, radius + margin, 0.01))
    assert set(cell_list.large.tolist()) <= set(fast.tolist()) and cell_list.large.size > 0
    # without the margin the grid is back to the bed's own radii
    np.testing.assert_array_equal(cell_list_pairs(cell_list, position, 0.01),
                                  brute_force_pairs(position, radius, 0.01))
    assert cell_list.large.size == 0


@pytest.mark.parametrize("dim", [2, 3])
def test_a_bed_whose_margins_grow_together_stays_binned(dim, rng):
    """A shaken bed: every body's margin about the same and larger than its radius. The
    pairs are the grown radii's, and only the one body much larger than the rest (an
    intruder) is queried: the threshold follows the typical reach, not the radius alone (all
    bodies queried is a search of all pairs)."""
    n = 1500
    position = rng.random((n, dim)) * (10.0 if dim == 2 else 4.0)
    radius = rng.uniform(0.05, 0.1, n)
    radius[7] = 0.5
    margin = rng.uniform(0.12, 0.15, n)
    cell_list = CellList(radius, dim)
    pairs = cell_list_pairs_with_margin(cell_list, position, 0.01, margin)
    np.testing.assert_array_equal(pairs, brute_force_pairs(position, radius + margin, 0.01))
    assert cell_list.large.tolist() == [7]


def cell_list_pairs_with_margin(cell_list, position, eps, margin):
    start, partners = cell_list.update(position, eps, margin)
    first = np.repeat(np.arange(position.shape[0]), np.diff(start))
    return np.stack([first, partners], axis=1)


def test_a_recheck_set_keeps_the_pairs_and_planes_of_the_last_and_the_drums_of_the_new():
    """merge_kept: the recheck's set only grows (a contact a solve had stays in), in key
    order; a drum contact (wall index past the planes, with rows of its own find) is taken
    from the new set only."""
    from granular.contact import ContactSet, merge_kept

    def contact_set(rows, planes_rows=2):
        body_a, body_b, wall, key = (np.array(c, np.int64) for c in zip(*rows))
        n = len(rows)
        return ContactSet(body_a, body_b, wall, key, -0.001 * key, np.tile([0.0, 1.0], (n, 1)),
                          np.full(n, 0.5), np.zeros(planes_rows + 1), None)

    kept = contact_set([(0, 1, -1, 1), (0, -1, 0, 5), (2, 3, -1, 9), (1, -1, 2, 40)])
    found = contact_set([(0, 1, -1, 1), (1, 2, -1, 7), (3, -1, 2, 41)])
    merged = merge_kept(kept, found, planes=2)
    assert merged.key.tolist() == [1, 5, 7, 9, 41]     # kept's drum contact 40 is not kept
    np.testing.assert_array_equal(merged.gap, -0.001 * merged.key)
    assert merged.body_b.tolist() == [1, -1, 2, 3, -1]
    assert merged.wall.tolist() == [-1, 0, -1, -1, 2]
    assert merged.wall_material is found.wall_material
    assert merge_kept(found, found, planes=2) is found


@pytest.mark.parametrize("dim", [2, 3])
def test_the_recheck_asks_the_candidates_what_the_built_contacts_would_answer(dim):
    """left_out_overlap (the recheck's first question, integrate/stepper.py) says whether a
    contact the step's set leaves out would end the step overlapping by more than a limit at
    the solved velocity, without building the contacts: on random velocities of a pile in
    its box it answers as the contacts built by both velocities and merged with the set do
    (the recheck's full answer), both ways, pairs and planes alike."""
    from granular.contact import ContactFinder, left_out_overlap, merge_kept, match_previous
    from granular.scene import settled_pile
    model, state = settled_pile(dim, 60 if dim == 2 else 120, seed=1).build()
    rng = np.random.default_rng(dim)
    position = state.position
    eps, h = 0.002, 0.01
    normal = model.walls.normal
    # the gap of each plane's nearest body: the planes are moved to within a few eps of it
    nearest = np.min(np.einsum("bwd,wd->bw", position[:, None, :] - model.walls.point, normal)
                     - model.radius[:, None], axis=0)
    wall_margin = np.zeros(model.walls.count)
    finder, finder_after = ContactFinder(dim), ContactFinder(dim)
    answers = {"pairs": set(), "planes": set()}
    for trial in range(200):
        before = rng.normal(0.0, 0.02, position.shape)
        after = rng.normal(0.0, 0.02 + 0.002 * trial, position.shape)
        wall_velocity = rng.normal(0.0, 0.05, (model.walls.count, dim))
        wall_point = model.walls.point + (nearest - rng.uniform(0.0, 3 * eps))[:, None] * normal
        reach = h * (np.abs(before).max() + np.abs(after).max() + np.abs(wall_velocity).max())
        pair_start, pair_j = CellList(model.radius, dim).update(position, eps + 2 * reach)
        contacts = finder.find(model, position, eps, pair_start, pair_j, wall_point,
                               wall_margin, before, wall_velocity, h)
        found = finder_after.find(model, position, eps, pair_start, pair_j, wall_point,
                                  wall_margin, before, wall_velocity, h, 0.0, after)
        union = merge_kept(contacts, found, model.walls.count)
        index, _ = match_previous(contacts.key, union.key)
        new = np.flatnonzero(index < 0)
        b, w = union.body_b[new], union.wall[new]
        other = np.where((b >= 0)[:, None], after[np.maximum(b, 0)],
                         wall_velocity[np.maximum(w, 0)])
        closing = -np.einsum("ij,ij->i", after[union.body_a[new]] - other, union.normal[new])
        limit = -0.1 * eps
        end = union.gap[new] - h * closing
        built = bool(np.any(end < limit))
        asked = left_out_overlap(model, position, after, pair_start, pair_j, wall_point,
                                 wall_velocity, contacts.key, h, limit)
        assert asked == built, trial
        answers["pairs"].add(bool(np.any(end[b >= 0] < limit)))
        answers["planes"].add(bool(np.any(end[b < 0] < limit)))
    assert answers == {"pairs": {False, True}, "planes": {False, True}}
