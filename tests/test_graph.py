"""Graph matrices of eqs 1-2, with the paper's Figure 1 as a fixed vector."""

import numpy as np
import pytest

from formation.graph import (
    GraphError,
    adjacency_from_edges,
    algebraic_connectivity,
    degree_matrix,
    group_laplacian,
    laplacian,
    topology_edges,
    unreachable_from,
)
from formation.mission import Group, Vehicle

FIG1_EDGES = [(0, 2), (1, 2), (2, 3), (2, 4), (3, 4)]  # 1-3, 2-3, 3-4, 3-5, 4-5


def test_figure_1_matrices():
    adj = adjacency_from_edges(5, FIG1_EDGES)
    np.testing.assert_array_equal(degree_matrix(adj), np.diag([1, 1, 4, 2, 2]))
    np.testing.assert_array_equal(
        adj, [[0, 0, 1, 0, 0], [0, 0, 1, 0, 0], [1, 1, 0, 1, 1], [0, 0, 1, 0, 1], [0, 0, 1, 1, 0]]
    )
    np.testing.assert_array_equal(
        laplacian(adj), [[1, 0, -1, 0, 0], [0, 1, -1, 0, 0], [-1, -1, 4, -1, -1], [0, 0, -1, 2, -1], [0, 0, -1, -1, 2]]
    )


def test_laplacian_is_symmetric_psd_with_one_zero_eigenvalue_when_connected():
    lap = laplacian(adjacency_from_edges(5, FIG1_EDGES))
    eig = np.linalg.eigvalsh(lap)
    assert np.allclose(lap, lap.T)
    assert eig.min() > -1e-12 and abs(eig[0]) < 1e-12
    assert algebraic_connectivity(lap) > 0.5
    assert np.allclose(lap.sum(axis=1), 0)


@pytest.mark.parametrize("topology,count", [("complete", 10), ("ring", 5), ("chain", 4), ("star", 4)])
def test_named_topologies(topology, count):
    edges = topology_edges(topology, 5, leader=2)
    assert len(edges) == count
    assert unreachable_from(adjacency_from_edges(5, edges), 2).size == 0


def test_star_is_centred_on_the_leader():
    assert sorted(topology_edges("star", 4, leader=3)) == [(3, 0), (3, 1), (3, 2)]


def test_bad_edges_are_refused():
    with pytest.raises(GraphError, match="out of range"):
        adjacency_from_edges(3, [(0, 3)])
    with pytest.raises(GraphError, match="self-loop"):
        adjacency_from_edges(3, [(1, 1)])


def _group(edges):
    vehicles = tuple(
        Vehicle(name=n, role="leader" if n == "L" else "follower", position_m=(0.0, 0.0)) for n in ("L", "a", "b", "c")
    )
    return Group(name="g", goal_m=(0.0, 0.0), altitude_m=10.0, vehicles=vehicles, topology="edges", edges=edges)


def test_follower_without_path_from_leader_is_named():
    with pytest.raises(GraphError, match="no path from the leader to c"):
        group_laplacian(_group((("L", "a"), ("a", "b"))))


def test_reachable_through_other_followers_is_fine():
    lap, leader = group_laplacian(_group((("L", "a"), ("a", "b"), ("b", "c"))))
    assert leader == 0 and lap[3, 3] == 1


def test_follower_graph_splits_off_the_leader():
    from formation.plan import follower_graph

    group = _group((("L", "a"), ("a", "b"), ("b", "c"), ("L", "c")))
    lap, pinning, leader = follower_graph(group)
    assert leader == 0
    np.testing.assert_array_equal(pinning, [0, 1, 0, 1])
    np.testing.assert_array_equal(lap, [[0, 0, 0, 0], [0, 1, -1, 0], [0, -1, 2, -1], [0, 0, -1, 1]])
