"""Communication graphs of a formation (paper section 2.1, eqs 1-2).

Nodes are a group's vehicles in mission order; the graph is undirected with 0/1
weights. ``L = D - A``. A follower with no path to the leader never converges
(docs/method.md, interpretation 3: nothing pins it), so such a graph is rejected.

This module sits below formation.mission (which checks every group's graph with
:func:`group_laplacian` when it parses a mission): it takes a group by its shape,
:class:`GroupShape`, and imports nothing of the mission.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order

from formation.errors import FormationError


class GraphError(FormationError):
    """The graph is malformed or some follower cannot be reached from the leader."""


class VehicleShape(Protocol):
    """What the graph reads of a vehicle (formation.mission.Vehicle is one)."""

    @property
    def name(self) -> str: ...

    @property
    def role(self) -> str: ...


class GroupShape(Protocol):
    """What the graph reads of a group (formation.mission.Group is one): its vehicles in
    mission order, one of them the leader; the topology, and with "edges" the name pairs."""

    @property
    def vehicles(self) -> Sequence[VehicleShape]: ...

    @property
    def topology(self) -> str: ...

    @property
    def edges(self) -> Sequence[tuple[str, str]]: ...


def adjacency_from_edges(n: int, edges: list[tuple[int, int]] | np.ndarray) -> np.ndarray:
    """Symmetric 0/1 adjacency matrix A of eq 2 from an undirected edge list."""
    adj = np.zeros((n, n))
    edges = np.asarray(edges, dtype=int).reshape(-1, 2)
    if edges.size and (edges.min() < 0 or edges.max() >= n):
        raise GraphError(f"edge endpoint out of range 0..{n - 1}")
    if np.any(edges[:, 0] == edges[:, 1]):
        raise GraphError("self-loops are not allowed")
    adj[edges[:, 0], edges[:, 1]] = 1.0
    adj[edges[:, 1], edges[:, 0]] = 1.0
    return adj


def degree_matrix(adj: np.ndarray) -> np.ndarray:
    """Diagonal degree matrix D of eq 1."""
    return np.diag(adj.sum(axis=1))


def laplacian(adj: np.ndarray) -> np.ndarray:
    """Graph Laplacian L = D - A (symmetric positive semidefinite for undirected A)."""
    return degree_matrix(adj) - adj


def topology_edges(topology: str, n: int, leader: int) -> list[tuple[int, int]]:
    """Edges of a named topology over nodes 0..n-1.

    complete: every pair; ring: i-(i+1) and (n-1)-0; chain: i-(i+1) in order;
    star: leader to everyone.
    """
    nodes = list(range(n))
    if topology == "complete":
        return [(i, j) for i in nodes for j in nodes if i < j]
    if topology == "chain":
        return [(i, i + 1) for i in range(n - 1)]
    if topology == "ring":
        if n < 3:
            return [(i, i + 1) for i in range(n - 1)]
        return [(i, (i + 1) % n) for i in nodes]
    if topology == "star":
        return [(leader, j) for j in nodes if j != leader]
    raise GraphError(f"unknown topology {topology!r}")


def unreachable_from(adj: np.ndarray, root: int) -> np.ndarray:
    """Indices of nodes with no path from ``root``."""
    order = breadth_first_order(csr_matrix(adj), root, directed=False, return_predecessors=False)
    mask = np.ones(adj.shape[0], dtype=bool)
    mask[order] = False
    return np.flatnonzero(mask)


def algebraic_connectivity(lap: np.ndarray) -> float:
    """Second smallest eigenvalue of L; > 0 exactly when the graph is connected."""
    eig = np.linalg.eigvalsh(lap)
    return float(eig[1]) if eig.size > 1 else 0.0


def group_laplacian(group: GroupShape) -> tuple[np.ndarray, int]:
    """Laplacian of a mission group's graph and the leader's node index.

    Raises GraphError naming the followers that have no path from the leader.
    """
    names = [v.name for v in group.vehicles]
    leader = next(i for i, v in enumerate(group.vehicles) if v.role == "leader")
    if group.topology == "edges":
        edges = [(names.index(a), names.index(b)) for a, b in group.edges]
    else:
        edges = topology_edges(group.topology, len(names), leader)
    adj = adjacency_from_edges(len(names), edges)
    lost = unreachable_from(adj, leader)
    if lost.size:
        raise GraphError("no path from the leader to " + ", ".join(names[i] for i in lost))
    return laplacian(adj), leader
