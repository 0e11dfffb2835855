"""Follower graph: constructors agree, and every invalid graph is rejected with a clear message."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.errors import ConfigError
from controllers.graphs.graph import Graph, connected_components

# The paper's Section 4 graph (5 followers) and pinning.
PAPER_L = np.array(
    [
        [1, 0, -1, 0, 0],
        [0, 2, -1, 0, -1],
        [-1, -1, 2, 0, 0],
        [0, 0, 0, 1, -1],
        [0, -1, 0, -1, 2],
    ],
    dtype=float,
)
PAPER_GAMMA = [1.0, 0.0, 1.0, 1.0, 0.0]
PAPER_EDGES = [(0, 2), (1, 2), (1, 4), (3, 4)]


def test_constructors_agree_on_paper_graph():
    g_lap = Graph.from_laplacian(PAPER_L, PAPER_GAMMA)
    g_adj = Graph(np.diag(np.diag(PAPER_L)) - PAPER_L, PAPER_GAMMA)
    g_edge = Graph.from_edges(5, PAPER_EDGES, PAPER_GAMMA)
    for g in (g_lap, g_adj, g_edge):
        np.testing.assert_array_equal(g.laplacian, PAPER_L)
        np.testing.assert_array_equal(g.pinning, PAPER_GAMMA)
        np.testing.assert_array_equal(g.h_matrix, PAPER_L + np.diag(PAPER_GAMMA))
    np.testing.assert_array_equal(g_lap.adjacency, g_edge.adjacency)
    np.testing.assert_array_equal(g_adj.adjacency, g_edge.adjacency)
    assert g_lap.n == 5
    np.testing.assert_array_equal(g_lap.neighbours(1), [2, 4])
    np.testing.assert_array_equal(g_lap.neighbours(3), [4])


def test_weighted_constructors_agree():
    rng = np.random.default_rng(3)
    n = 6
    edges = [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (0, 3), (1, 5)]
    w = rng.uniform(0.2, 3.0, len(edges))
    pin = np.array([0.0, 0.5, 0.0, 0.0, 2.0, 0.0])
    g_edge = Graph.from_edges(n, edges, pin, w)
    g_lap = Graph.from_laplacian(g_edge.laplacian, pin)
    g_adj = Graph(g_edge.adjacency.copy(), pin)
    np.testing.assert_allclose(g_lap.adjacency, g_edge.adjacency, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(g_adj.adjacency, g_edge.adjacency)
    assert g_edge.adjacency[1, 5] == w[-1] and g_edge.adjacency[5, 1] == w[-1]
    np.testing.assert_allclose(g_edge.laplacian.sum(axis=1), 0.0, atol=1e-12)
    # L + Gamma is positive definite for a connected graph with a pinned follower
    assert np.linalg.eigvalsh(g_edge.h_matrix)[0] > 0


def test_ring_and_single_node():
    g = Graph.ring(4, pinned=(2,), weight=2.0, gamma=3.0)
    np.testing.assert_array_equal(np.diag(g.laplacian), [4.0, 4.0, 4.0, 4.0])
    np.testing.assert_array_equal(g.pinning, [0, 0, 3.0, 0])
    g1 = Graph.ring(1)
    assert g1.n == 1 and g1.h_matrix[0, 0] == 1.0


def test_graph_arrays_are_read_only():
    g = Graph.from_laplacian(PAPER_L, PAPER_GAMMA)
    with pytest.raises(ValueError):
        g.adjacency[0, 1] = 5.0
    with pytest.raises(ValueError):
        g.pinning[0] = 5.0


def test_non_square():
    with pytest.raises(ConfigError, match=r"square.*\(2, 3\)"):
        Graph(np.zeros((2, 3)), [1, 0])
    with pytest.raises(ConfigError, match=r"laplacian must be a square.*\(3, 2\)"):
        Graph.from_laplacian(np.zeros((3, 2)), [1, 0, 0])


def test_asymmetric():
    with pytest.raises(ConfigError, match=r"undirected: a\[0,1\] = 1.0 but a\[1,0\] = 2.0"):
        Graph(np.array([[0.0, 1.0], [2.0, 0.0]]), [1, 0])


def test_negative_weight():
    with pytest.raises(ConfigError, match=r"non-negative: a\[0,1\] = -1.0"):
        Graph(np.array([[0.0, -1.0], [-1.0, 0.0]]), [1, 0])
    # a Laplacian with a positive off-diagonal entry means a negative weight
    with pytest.raises(ConfigError, match="non-negative"):
        Graph.from_laplacian([[-1.0, 1.0], [1.0, -1.0]], [1, 0])
    with pytest.raises(ConfigError, match="non-negative"):
        Graph.from_edges(2, [(0, 1)], [1, 0], weights=[-0.5])


def test_laplacian_rows_must_sum_to_zero():
    with pytest.raises(ConfigError, match="row 1 sums to 1"):
        Graph.from_laplacian([[1.0, -1.0], [-1.0, 2.0]], [1, 0])


def test_self_loop():
    with pytest.raises(ConfigError, match=r"self-loops.*a\[1,1\] = 0.5"):
        Graph(np.array([[0.0, 1.0], [1.0, 0.5]]), [1, 0])
    with pytest.raises(ConfigError, match=r"edge \(1, 1\) is a self-loop"):
        Graph.from_edges(3, [(0, 1), (1, 1)], [1, 0, 0])


def test_edge_outside_range():
    with pytest.raises(ConfigError, match=r"edge \(0, 3\).*outside 0..2"):
        Graph.from_edges(3, [(0, 3)], [1, 0, 0])
    with pytest.raises(ConfigError, match="2 edges but 1 weights"):
        Graph.from_edges(3, [(0, 1), (1, 2)], [1, 0, 0], weights=[1.0])


def test_not_connected_names_components():
    # two components: {0, 2} and {1, 3, 4}
    with pytest.raises(ConfigError, match=r"not connected: components \[\[0, 2\], \[1, 3, 4\]\]"):
        Graph.from_edges(5, [(0, 2), (1, 3), (3, 4)], [1, 1, 0, 0, 0])
    # an isolated follower
    with pytest.raises(ConfigError, match=r"components \[\[0, 1\], \[2\]\]"):
        Graph.from_edges(3, [(0, 1)], [1, 0, 0])


def test_connected_components_helper():
    adj = np.zeros((5, 5))
    for i, j in [(0, 4), (1, 2)]:
        adj[i, j] = adj[j, i] = 1.0
    assert connected_components(adj) == [[0, 4], [1, 2], [3]]


def test_no_pinned_follower():
    with pytest.raises(ConfigError, match="no follower is pinned"):
        Graph.from_laplacian(PAPER_L, np.zeros(5))


def test_wrong_pinning_shape():
    with pytest.raises(ConfigError,
                       match=r"pinning must have shape \(5,\) for 5 followers, got \(4,\)"):
        Graph.from_laplacian(PAPER_L, [1, 0, 1, 1])


def test_negative_or_nan_pinning():
    with pytest.raises(ConfigError, match=r"pinning gains must be finite and >= 0.*-1.0"):
        Graph.from_laplacian(PAPER_L, [1, 0, -1, 1, 0])
    with pytest.raises(ConfigError, match="pinning gains must be finite"):
        Graph.from_laplacian(PAPER_L, [1, 0, np.nan, 1, 0])


def test_nan_weight():
    adj = np.array([[0.0, np.nan], [np.nan, 0.0]])
    with pytest.raises(ConfigError, match="non-finite weight"):
        Graph(adj, [1, 0])
    with pytest.raises(ConfigError, match="non-finite weight"):
        Graph.from_edges(2, [(0, 1)], [1, 0], weights=[np.inf])


def test_empty_graph():
    with pytest.raises(ConfigError, match="at least one follower"):
        Graph(np.zeros((0, 0)), [])


# -- directed graphs and the leader's reach ---------------------------------------------------
def _plain_reach(adj, pinned):
    """Breadth-first search from the leader, one follower at a time (the plain reference)."""
    n = len(pinned)
    reached = [bool(p) for p in pinned]
    queue = [i for i in range(n) if reached[i]]
    while queue:
        j = queue.pop(0)
        for i in range(n):
            if adj[i][j] and not reached[i]:  # i hears j
                reached[i] = True
                queue.append(i)
    return reached


def test_reachable_from_leader_against_a_plain_search():
    from controllers.graphs.graph import has_rooted_spanning_tree, reachable_from_leader

    rng = np.random.default_rng(4)
    seen = {True: 0, False: 0}
    for _ in range(300):
        n = int(rng.integers(1, 9))
        adj = rng.random((n, n)) < rng.uniform(0.05, 0.5)
        np.fill_diagonal(adj, False)
        pinned = rng.random(n) < 0.25
        want = _plain_reach(adj, pinned)
        got = reachable_from_leader(adj, pinned)
        assert got.dtype == bool and got.shape == (n,)
        assert got.tolist() == want
        assert has_rooted_spanning_tree(adj, pinned) == all(want)
        seen[all(want)] += 1
    assert min(seen.values()) > 20  # both answers exercised


def test_reachable_follows_the_direction_of_the_links():
    from controllers.graphs.graph import has_rooted_spanning_tree, reachable_from_leader

    hears = np.zeros((3, 3), bool)
    hears[1, 0] = hears[2, 1] = True  # 1 hears 0, 2 hears 1
    assert reachable_from_leader(hears, [True, False, False]).tolist() == [True, True, True]
    # the leader pinned at the end of the chain reaches only that follower
    assert reachable_from_leader(hears, [False, False, True]).tolist() == [False, False, True]
    assert not has_rooted_spanning_tree(hears, [False, False, True])
    assert not has_rooted_spanning_tree(hears, [False, False, False])
    with pytest.raises(ConfigError, match="shape"):
        reachable_from_leader(hears, [True, False])


def test_directed_edges_mean_j_hears_i():
    g = Graph.from_edges(3, [(0, 1), (1, 2)], [1.0, 0.0, 0.0], directed=True)
    assert g.directed and g.unreachable == []
    np.testing.assert_array_equal(g.adjacency, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    # the in-degree Laplacian: row i over the followers i hears, rows sum to zero
    np.testing.assert_array_equal(g.laplacian, [[0, 0, 0], [-1, 1, 0], [0, -1, 1]])
    np.testing.assert_array_equal(g.neighbours(1), [0])
    np.testing.assert_array_equal(g.receivers(1), [2])
    # an asymmetric adjacency is a directed graph only when it says so
    with pytest.raises(ConfigError, match="directed = true"):
        Graph(g.adjacency, g.pinning)
    same = Graph(g.adjacency, g.pinning, directed=True)
    np.testing.assert_array_equal(same.h_matrix, g.h_matrix)
    lap = Graph.from_laplacian(g.laplacian, g.pinning, directed=True)
    np.testing.assert_array_equal(lap.adjacency, g.adjacency)


def test_directed_graph_without_a_rooted_tree_names_the_unreachable():
    from controllers.errors import BadGraph

    # 0 -> 1 -> 2 and 3 -> 2, leader pinned at 0: 3 only speaks, nobody reaches it
    with pytest.raises(BadGraph, match=r"cannot reach followers \[3\]"):
        Graph.from_edges(4, [(0, 1), (1, 2), (3, 2)], [1.0, 0, 0, 0], directed=True)
    # pinned at the wrong end: 0 and 1 unreachable
    with pytest.raises(BadGraph, match=r"cannot reach followers \[0, 1\]"):
        Graph.from_edges(3, [(0, 1), (1, 2)], [0, 0, 1.0], directed=True)
    with pytest.raises(BadGraph, match="no follower is pinned"):
        Graph.from_edges(3, [(0, 1), (1, 2)], [0, 0, 0], directed=True)
    # a graph a schedule visits for a while may leave followers out, and says which
    g = Graph.from_edges(4, [(0, 1), (1, 2), (3, 2)], [1.0, 0, 0, 0], directed=True,
                         rooted=False)
    assert g.unreachable == [3]
    u = Graph.from_edges(4, [(0, 1), (2, 3)], [1.0, 0, 0, 0], rooted=False)
    assert u.unreachable == [2, 3]
