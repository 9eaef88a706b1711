"""A lazy probabilistic roadmap kept across requests and re-validated lazily against each new scene.

Why our own roadmap: the OMPL 2.0 Python bindings expose ``PRM`` and ``PRMstar`` but not ``LazyPRM``, and
OMPL's PRM keeps no way to re-validate its edges when the validity checker changes (a new scene): it would have
to be rebuilt per request, checking every edge of the graph. Here (seed 000 section 3.2's PRM, in its lazy
form, Bohlin & Kavraki 2000):

- the vertices are ``size`` uniform samples of the arm joints inside the limits (seeded numpy RNG), joined to
  their k nearest neighbours in the weighted-L1 metric (``CollisionChecker.distance``, a kd-tree). Building it
  checks nothing, so it costs milliseconds; it is made once per robot and kept;
- validity (vertex and edge: unknown / valid / invalid) is cached per hand configuration (the hand's joints
  are fixed during transit) and reset when the scene token changes: a new scene re-validates only what its
  queries' paths touch;
- a query joins the start and the goal to their k nearest vertices (and to each other), runs Dijkstra
  (``scipy.sparse.csgraph``) over the edges not known to be invalid, checks the found path's vertices and its
  edges not known to be valid (all in one batch of the checker, each edge coarse-to-fine and stopping at its
  first collision), marks what fails and searches again, until a path is fully valid, the graph has no path
  left (``None``), or the deadline passes (``None``). Marking every invalid edge of a path at once, not only the first,
  leaves the answer unchanged: the first fully valid path found is the shortest through the graph's valid
  vertices and edges either way (the graph searched always holds them all).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from stairgrasp.services.planning.checker import CollisionChecker
from stairgrasp.services.planning.scene import PlanningScene

__all__ = ["Roadmap", "RoadmapStats"]

log = logging.getLogger(__name__)

_UNKNOWN, _VALID, _INVALID = 0, 1, -1


@dataclass
class RoadmapStats:
    """Counters (not times) of a roadmap's life: what it cost and what it served."""

    builds: int = 0  # times the graph was built (1 for a kept roadmap)
    queries: int = 0  # queries answered (found or not)
    served: int = 0  # queries answered with a path through the roadmap's vertices or the direct edge
    vertex_checks: int = 0  # vertex validity checks run
    edge_checks: int = 0  # edge motion checks run
    searches: int = 0  # Dijkstra runs
    scene_resets: int = 0  # times the scene caches were reset


@dataclass
class _Validity:
    """Per hand configuration: vertex and edge status in the current scene."""

    vertex_scene: np.ndarray
    edge_scene: np.ndarray
    scene_token: int = -1


@dataclass
class Roadmap:
    """The roadmap of one robot: vertices (N, n_arm) [rad], undirected edges (E, 2) and their lengths [m]."""

    checker: CollisionChecker
    size: int
    neighbours: int
    resolution: float
    seed: int
    stats: RoadmapStats = field(default_factory=RoadmapStats)

    def __post_init__(self) -> None:
        model = self.checker.model
        rng = np.random.default_rng(self.seed)
        self.vertices = rng.uniform(model.arm_lower, model.arm_upper, (self.size, model.n_arm))
        self._w_arm = self.checker.weights[:model.n_arm]
        self._tree = cKDTree(self.vertices * self._w_arm)
        k = min(self.neighbours + 1, self.size)
        _, idx = self._tree.query(self.vertices * self._w_arm, k=k, p=1)
        pairs = np.sort(np.stack([np.repeat(np.arange(self.size), k - 1), idx[:, 1:].ravel()], axis=1), axis=1)
        self.edges = np.unique(pairs[pairs[:, 0] != pairs[:, 1]], axis=0)
        self.lengths = self.checker.distance(self.vertices[self.edges[:, 0]], self.vertices[self.edges[:, 1]])
        self._edge_keys = self.edges[:, 0] * self.size + self.edges[:, 1]  # sorted (np.unique)
        self._validity: dict[bytes, _Validity] = {}
        self.stats.builds += 1
        log.debug("roadmap: %d vertices, %d edges", self.size, len(self.edges))

    # ------------------------------------------------------------------------------------------ caches
    def _cache(self, q_hand: np.ndarray, scene: PlanningScene) -> _Validity:
        key = np.round(q_hand, 9).tobytes()
        v = self._validity.get(key)
        if v is None:
            z = lambda n: np.zeros(n, dtype=np.int8)  # noqa: E731
            v = self._validity[key] = _Validity(z(self.size), z(len(self.edges)))
        if v.scene_token != scene.token:
            v.vertex_scene[:] = _UNKNOWN
            v.edge_scene[:] = _UNKNOWN
            v.scene_token = scene.token
            self.stats.scene_resets += 1
        return v

    def _full(self, q_arm: np.ndarray, q_hand: np.ndarray) -> np.ndarray:
        return np.concatenate((q_arm, q_hand))

    # ------------------------------------------------------------------------------------------- query
    def query(self, start: np.ndarray, goal: np.ndarray, q_hand: np.ndarray, scene: PlanningScene,
              deadline: float) -> np.ndarray | None:
        """A valid path (P, n_arm) from start to goal (both (n_arm,), assumed valid), the hand fixed at q_hand,
        in this scene; None when the roadmap holds none or the deadline (``time.monotonic``) passes."""
        self.stats.queries += 1
        ck, full, res = self.checker, scene.full, self.resolution
        cache = self._cache(q_hand, scene)
        N = self.size
        start, goal = np.asarray(start, float), np.asarray(goal, float)

        # temporary edges: start (node N) and goal (node N + 1) to their nearest vertices, and to each other
        k = min(self.neighbours, N)
        tmp: list[tuple[int, int, float]] = [(N, N + 1, float(ck.distance(start, goal)))]
        for node, q in ((N, start), (N + 1, goal)):
            d, idx = self._tree.query(q * self._w_arm, k=k, p=1)
            tmp.extend((node, int(j), float(dj)) for dj, j in zip(np.atleast_1d(d), np.atleast_1d(idx)))
        tmp_status = np.zeros(len(tmp), dtype=np.int8)
        tmp_i = np.array([t[0] for t in tmp]), np.array([t[1] for t in tmp]), np.array([t[2] for t in tmp])

        def q_of(node: int) -> np.ndarray:
            return start if node == N else goal if node == N + 1 else self.vertices[node]

        while time.monotonic() < deadline:
            v_ok = cache.vertex_scene != _INVALID
            v_ok = np.concatenate((v_ok, [True, True]))
            e_ok = cache.edge_scene != _INVALID
            e_ok &= v_ok[self.edges[:, 0]] & v_ok[self.edges[:, 1]]
            t_ok = (tmp_status != _INVALID) & v_ok[tmp_i[1]]
            rows = np.concatenate((self.edges[e_ok, 0], tmp_i[0][t_ok]))
            cols = np.concatenate((self.edges[e_ok, 1], tmp_i[1][t_ok]))
            w = np.concatenate((self.lengths[e_ok], tmp_i[2][t_ok])) + 1e-9
            graph = coo_matrix((w, (rows, cols)), shape=(N + 2, N + 2)).tocsr()
            self.stats.searches += 1
            dist, pred = dijkstra(graph, directed=False, indices=N, return_predecessors=True)
            if not np.isfinite(dist[N + 1]):
                return None
            path = [N + 1]
            while path[-1] != N:
                path.append(int(pred[path[-1]]))
            path.reverse()
            # the path's vertices and every edge of it not known to be valid, in one batch of the checker (each
            # edge coarse-to-fine, stopping at its first collision)
            inner = [p for p in path[1:-1] if cache.vertex_scene[p] == _UNKNOWN]
            todo: list[tuple[bool, int, int, int]] = []  # (temporary?, index, node a, node b)
            for a, b in zip(path[:-1], path[1:]):
                if a >= N or b >= N:  # a temporary edge
                    t = next(i for i, (ta, tb, _) in enumerate(tmp) if {ta, tb} == {a, b})
                    if tmp_status[t] == _UNKNOWN:
                        todo.append((True, t, a, b))
                    continue
                e = int(np.searchsorted(self._edge_keys, min(a, b) * N + max(a, b)))
                if cache.edge_scene[e] == _UNKNOWN:
                    todo.append((False, e, a, b))
            if inner or todo:
                self.stats.vertex_checks += len(inner)
                self.stats.edge_checks += len(todo)
                states = np.stack([self._full(self.vertices[p], q_hand) for p in inner]) if inner \
                    else np.zeros((0, len(start) + len(q_hand)))
                v_ok, e_ok = ck.check(states, [(self._full(q_of(a), q_hand), self._full(q_of(b), q_hand))
                                               for _, _, a, b in todo], res, full)
                for p, good in zip(inner, v_ok):
                    cache.vertex_scene[p] = _VALID if good else _INVALID
                for (temporary, i, _, _), good in zip(todo, e_ok):
                    (tmp_status if temporary else cache.edge_scene)[i] = _VALID if good else _INVALID
                if not (v_ok.all() and e_ok.all()):
                    continue
            self.stats.served += 1
            return np.stack([q_of(p) for p in path])
        return None
