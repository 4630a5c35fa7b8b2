"""The shell model on a record's own cells (issue 23): run_cells' invariants, its free speed (substeps),
its exit rate, the record-like transitions, arrivals with a backlog, and bad input."""
from __future__ import annotations

import numpy as np
import pytest

from continuum.shell_model import run_cells


def _ones(cap):
    return [np.ones(c + 1) for c in cap]


def test_particles_are_conserved_with_arrivals_and_a_backlog():
    cap = np.array([4, 6, 8, 9])
    arr = np.r_[np.full(10, 12), np.zeros(190, int)]  # more than the outermost cell (9) takes at once
    r = run_cells(capacity=cap, p_table=[np.full(c + 1, 0.3) for c in cap], exit_fraction_per_substep=0.2,
                  substeps=2.5, steps=200, seed=4, initial_occupancy=[4, 0, 3, 9], arrivals=arr)
    assert r.balance_max == 0.0
    assert r.delivered.sum() + r.backlog == arr.sum()
    assert 16 + r.delivered.sum() == r.outflow.sum() + r.final_occupancy.sum()
    assert (r.occupancy <= cap).all() and (r.occupancy >= 0).all()
    assert r.backlog == 0 and r.delivered[10:].sum() > 0  # the backlog waited, then went in


def test_substeps_are_the_free_speed_a_lone_particle_moves_lam_cells_per_step():
    # one particle in the outermost of 4 empty cells, p = 1: it moves one cell per substep, so with 3
    # substeps per recorded step it reaches the exit cell at the end of step 0 and leaves in step 1
    cap = np.array([5, 5, 5, 5])
    r = run_cells(capacity=cap, p_table=_ones(cap), exit_fraction_per_substep=1.0, substeps=3, steps=3, seed=0,
                  initial_occupancy=[0, 0, 0, 1])
    assert r.occupancy[0].tolist() == [1, 0, 0, 0] and r.outflow.tolist() == [0, 1, 0]
    r1 = run_cells(capacity=cap, p_table=_ones(cap), exit_fraction_per_substep=1.0, substeps=1, steps=5, seed=0,
                   initial_occupancy=[0, 0, 0, 1])
    assert r1.outflow.tolist() == [0, 0, 0, 1, 0]  # lam = 1: the paper's dt = dr / v0, one cell per step


def test_exit_rate_per_substep_and_fractional_substeps():
    # nothing moves between cells (p = 0); the exit cell empties at e per substep: after t steps of
    # lam substeps on average, E[N0] = C0 E[(1 - e)^K]^t with K = floor(lam) + Bernoulli(frac)
    cap = np.array([40, 3])
    lam, e, steps = 2.5, 0.05, 6
    runs = [run_cells(capacity=cap, p_table=[np.zeros(41), np.zeros(4)], exit_fraction_per_substep=e,
                      substeps=lam, steps=steps, seed=s, initial_occupancy=[40, 0]) for s in range(300)]
    n0 = np.array([r.occupancy[:, 0] for r in runs], float).mean(axis=0)
    per_step = 0.5 * (1 - e) ** 2 + 0.5 * (1 - e) ** 3
    expect = 40 * per_step ** np.arange(1, steps + 1)
    se = np.sqrt(40 * per_step ** np.arange(1, steps + 1) * (1 - per_step ** np.arange(1, steps + 1)) / 300)
    assert np.all(np.abs(n0 - expect) < 4.5 * se + 0.05)


def test_record_transitions_with_one_substep_are_the_fluxes():
    cap = np.array([6, 8, 10, 12])
    r = run_cells(capacity=cap, p_table=[np.full(c + 1, 0.6) for c in cap], exit_fraction_per_substep=0.5,
                  substeps=1, steps=300, seed=2, initial_occupancy=cap, arrivals=np.full(300, 2),
                  record_transitions=True)
    n, moved, inner = r.transitions
    occ = np.vstack([cap, r.occupancy])
    # with one substep every mover is a particle that was there at the step's start: the balance is exact
    for j in range(1, 3):
        assert np.array_equal(occ[1:, j], occ[:-1, j] - moved[:, j] + moved[:, j + 1])
    assert np.array_equal(moved[:, 0], r.outflow)
    assert np.array_equal(n, occ[:-1]) and np.array_equal(inner[:, 1:], occ[:-1, :-1])
    df = r.transitions_frame()
    assert (df["moved"] <= df["n"]).all() and set(df.columns) >= {"t", "shell", "n", "moved", "n_inner"}


def test_moves_counted_per_recorded_step_follow_one_minus_one_minus_p_to_the_lam():
    # a record-like "moved" (the particles of cell j at the step's start that are further in at its
    # end): with an empty exit cell that never fills (e = 1) and p = 0.2, a particle of cell 1 stays
    # with probability (1 - 0.2)^K over K substeps
    cap = np.array([200, 30])
    runs = [run_cells(capacity=cap, p_table=[np.zeros(201), np.full(31, 0.2)], exit_fraction_per_substep=1.0,
                      substeps=4, steps=1, seed=s, initial_occupancy=[0, 30], record_transitions=True)
            for s in range(400)]
    frac = np.mean([r.transitions[1][0, 1] / 30 for r in runs])
    assert frac == pytest.approx(1 - 0.8 ** 4, abs=0.01)


def test_results_do_not_depend_on_the_chunk_size():
    cap = np.array([5, 7, 9, 11, 13])
    kw = dict(capacity=cap, p_table=[np.linspace(1, 0.2, c + 1) for c in cap], exit_fraction_per_substep=0.3,
              substeps=3.7, steps=400, seed=9, initial_occupancy=[2, 3, 4, 5, 6], arrivals=np.full(400, 1),
              record_transitions=True)
    a, b = run_cells(**kw), run_cells(**kw, chunk_steps=7)
    assert np.array_equal(a.outflow, b.outflow) and np.array_equal(a.occupancy, b.occupancy)
    assert all(np.array_equal(x, y) for x, y in zip(a.transitions, b.transitions))


@pytest.mark.parametrize("kw, match", [
    (dict(capacity=[3]), "capacity"),
    (dict(capacity=[3, 0]), "capacity"),
    (dict(p_table=[np.ones(4)]), "p_table"),
    (dict(p_table=[np.ones(4), np.full(3, 1.5)]), r"p_table\[1\]"),
    (dict(substeps=0.5), "substeps"),
    (dict(exit_fraction_per_substep=1.5), "exit_fraction_per_substep"),
    (dict(initial_occupancy=[4, 0]), "initial_occupancy"),
    (dict(arrivals=[1, -1, 0]), "arrivals"),
])
def test_bad_input_names_the_argument(kw, match):
    base = dict(capacity=[3, 2], p_table=[np.ones(4), np.ones(3)], exit_fraction_per_substep=0.5, substeps=2,
                steps=3, seed=0)
    with pytest.raises(ValueError, match=match):
        run_cells(**{**base, **kw})
