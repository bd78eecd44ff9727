"""Pieces of the safety layer (skyform.safety.layer) by hand: who takes part in the anticipation,
and the constraint pairs against a k-d tree (both searches: the cells and the Verlet lists)."""

import numpy as np
from scipy.spatial import KDTree

from skyform.geometry.neighbours import Grid, verlet_build
from skyform.geometry.obstacles import ObstacleArrays
from skyform.safety import layer
from skyform.safety.layer import LayerState, constrain

NONE = ObstacleArrays.of([])
HEAD_ON = np.array([[0.0, 0, 10], [8.0, 0, 10]])


def test_a_drone_at_rest_does_not_turn_an_oncoming_one():
    # a flies +x at b, 8 m ahead and at rest: no turn (the constraints alone keep them apart)
    q = HEAD_ON + np.array([[0.1, 0, 0], [0, 0, 0]])
    st = LayerState()
    out, changed = constrain(HEAD_ON, q, NONE, 2.0, 0.2, st)
    assert st.deflections == 0 and changed == 0
    np.testing.assert_array_equal(out, q)
    # both moving (the same geometry): both turn (test_anticipation_turns_oncoming_drones_right)
    q2 = HEAD_ON + np.array([[0.1, 0, 0], [-0.1, 0, 0]])
    st2 = LayerState()
    constrain(HEAD_ON, q2, NONE, 2.0, 0.2, st2)
    assert st2.deflections == 2


def test_a_drone_left_out_of_the_anticipation_neither_turns_nor_is_turned_for():
    q = HEAD_ON + np.array([[0.1, 0, 0], [-0.1, 0, 0]])
    for turns, want in (([True, True], 2), ([True, False], 0), ([False, False], 0)):
        st = LayerState()
        out, _ = constrain(HEAD_ON, q, NONE, 2.0, 0.2, st, turns=np.array(turns))
        assert st.deflections == want, turns
        if want == 0:
            np.testing.assert_array_equal(out, q)  # far apart: the steps as desired


def _kd_pairs(p, r):
    pr = KDTree(p).query_pairs(r, output_type="ndarray")
    pr = pr[np.lexsort((pr[:, 1], pr[:, 0]))]
    return pr[:, 0], pr[:, 1]


def test_constraint_pairs_are_those_of_a_kd_tree_in_one_order():
    rng = np.random.default_rng(5)
    searched = listed = 0
    for case in range(6):
        n = 300
        p = rng.uniform(0, 12 + 6 * case, (n, 3))
        r = 2.3
        want_i, want_k = _kd_pairs(p, r)
        assert want_i.size > 0
        gi, gk = layer._pairs_within(p, r)  # a grid of their own
        np.testing.assert_array_equal(gi, want_i)
        np.testing.assert_array_equal(gk, want_k)
        # the planner's Verlet lists (cell 3 m + skin); few candidates kept: some drones search
        # the cells instead (nbc < 0)
        g = Grid(n, 4.5, candidates=4 + 4 * case)
        verlet_build(p, 4.5, g.arrays, np.empty(n, np.int64), np.empty(n))
        searched += int((g.nbc < 0).sum())
        listed += int((g.nbc >= 0).sum())
        vi, vk = layer._pairs_near(p, r, g.arrays, np.empty(n, np.int64), np.empty(n))
        np.testing.assert_array_equal(vi, want_i)
        np.testing.assert_array_equal(vk, want_k)
    assert searched > 50 and listed > 50  # both searches were exercised
