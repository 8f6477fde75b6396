"""Link-graph construction for learned templates: choose near-rigid links, make the graph
connected and 3-connected, and read bone chains and rigid groups off it.

Every function works on a symmetric (M, M) ``spread`` matrix: how much the distance of each
marker pair varies over the trial (``inf`` where the pair is never seen together).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree


def articulation_points(adj: np.ndarray, keep: np.ndarray) -> list[int]:
    """Vertices whose removal disconnects the kept subgraph (Hopcroft-Tarjan, iterative)."""
    nbrs = [np.flatnonzero(adj[v] & keep).tolist() if keep[v] else [] for v in range(len(adj))]
    disc = [-1] * len(adj)
    low = [0] * len(adj)
    out: set[int] = set()
    clock = 0
    for root in np.flatnonzero(keep).tolist():
        if disc[root] >= 0:
            continue
        disc[root] = low[root] = clock
        clock += 1
        children = 0
        stack = [(root, -1, iter(nbrs[root]))]
        while stack:
            v, parent, it = stack[-1]
            w = next(it, None)
            if w is None:
                stack.pop()
                if parent >= 0:
                    low[parent] = min(low[parent], low[v])
                    if parent != root and low[v] >= disc[parent]:
                        out.add(parent)
                continue
            if disc[w] < 0:
                disc[w] = low[w] = clock
                clock += 1
                if v == root:
                    children += 1
                stack.append((w, v, iter(nbrs[w])))
            elif w != parent:
                low[v] = min(low[v], disc[w])
        if children > 1:
            out.add(root)
    return sorted(out)


def _components(adj: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Component label of each kept vertex (-1 for removed ones)."""
    sub = adj[np.ix_(keep, keep)]
    _, lab = connected_components(csr_matrix(sub), directed=False)
    out = np.full(len(adj), -1)
    out[keep] = lab
    return out


def _join(adj: np.ndarray, spread: np.ndarray, label: np.ndarray) -> bool:
    """Add the least-varying pair between two different components; False if none can."""
    cross = (label[:, None] != label[None, :]) & (label[:, None] >= 0) & (label[None, :] >= 0)
    cost = np.where(cross & ~adj, spread, np.inf)
    i, j = np.unravel_index(np.argmin(cost), cost.shape)
    if not np.isfinite(cost[i, j]):
        return False
    adj[i, j] = adj[j, i] = True
    return True


def choose_links(spread: np.ndarray, degree: int = 3) -> np.ndarray:
    """(K, 2) marker pairs ``i < j``: each marker's ``degree`` least-varying partners, then
    the least-varying pairs that make the graph connected and, where at least 4 markers can
    be seen together, 3-connected (no one or two missing markers split it)."""
    m = len(spread)
    adj = np.zeros((m, m), dtype=bool)
    cost = spread.copy()
    np.fill_diagonal(cost, np.inf)
    for i in range(m):
        order = np.argsort(cost[i], kind="stable")[:degree]
        for j in order[np.isfinite(cost[i, order])]:
            adj[i, j] = adj[j, i] = True
    everyone = np.ones(m, dtype=bool)
    while True:  # connected
        label = _components(adj, everyone)
        if label.max() == 0 or not _join(adj, cost, label):
            break
    if m >= 4:  # no cut vertex, then no cut pair; added links never create a new cut
        for u in range(m):
            keep = everyone.copy()
            keep[u] = False
            for _ in range(m):  # G - u connected
                label = _components(adj, keep)
                if label.max() <= 0 or not _join(adj, cost, label):
                    break
        for u in range(m):  # G - u without cut vertices: no cut pair {u, v}
            for _ in range(m):
                keep = everyone.copy()
                keep[u] = False
                cut = articulation_points(adj, keep)
                if not cut:
                    break
                keep[cut[0]] = False
                label = _components(adj, keep)
                if label.max() <= 0 or not _join(adj, cost, label):
                    break
    i, j = np.nonzero(np.triu(adj, 1))
    return np.stack([i, j], axis=1).astype(np.int64)


def bone_chains(pairs: np.ndarray, weight: np.ndarray, m: int) -> list[list[int]]:
    """Chains of markers along the most rigid spanning tree of the link graph.

    The tree is rooted at its centre; each chain follows the child with the largest subtree,
    and a new chain starts, from the branching marker, at every other child. Each chain's
    first marker is the root or a marker of an earlier chain.
    """
    if m < 2 or len(pairs) == 0:
        return []
    w = np.asarray(weight, dtype=np.float64) + 1e-9  # scipy reads 0 as "no edge"
    graph = csr_matrix((w, (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    tree = minimum_spanning_tree(graph)
    tree = ((tree + tree.T) > 0).toarray()
    _, label = connected_components(csr_matrix(tree), directed=False)
    chains: list[list[int]] = []
    for comp in dict.fromkeys(label):
        nodes = np.flatnonzero(label == comp)
        if len(nodes) < 2:
            continue
        root = _centre(tree, nodes)
        parent, order = {root: -1}, [root]
        for node in order:  # breadth-first
            for nb in np.flatnonzero(tree[node]):
                if nb not in parent:
                    parent[nb] = node
                    order.append(nb)
        size = dict.fromkeys(order, 1)
        for node in reversed(order[1:]):
            size[parent[node]] += size[node]
        kids = {
            n: sorted((c for c in order if parent[c] == n), key=lambda c: -size[c]) for n in order
        }
        starts = [(root, root)]
        while starts:
            anchor, node = starts.pop(0)
            chain = [anchor] if anchor != node else []
            while True:
                chain.append(node)
                if not kids[node]:
                    break
                starts += [(node, c) for c in kids[node][1:]]
                node = kids[node][0]
            chains.append([int(c) for c in chain])
    return chains


def _centre(tree: np.ndarray, nodes: np.ndarray) -> int:
    """The node of least eccentricity (hops to the farthest node)."""
    best, best_ecc = int(nodes[0]), np.inf
    for start in nodes:
        dist = {int(start): 0}
        frontier = [int(start)]
        while frontier:
            nxt = []
            for n in frontier:
                for nb in np.flatnonzero(tree[n]):
                    if int(nb) not in dist:
                        dist[int(nb)] = dist[n] + 1
                        nxt.append(int(nb))
            frontier = nxt
        ecc = max(dist.values())
        if ecc < best_ecc:
            best, best_ecc = int(start), ecc
    return best


def rigid_groups(spread: np.ndarray, rigid: np.ndarray) -> list[list[int]]:
    """Groups of at least 3 markers whose every pairwise distance varies less than
    ``rigid`` (an (M, M) threshold), grown greedily from the most rigidly tied marker."""
    m = len(spread)
    tied = (spread <= rigid) & ~np.eye(m, dtype=bool)
    free = np.ones(m, dtype=bool)
    groups = []
    for seed in np.argsort(-tied.sum(axis=1), kind="stable"):
        if not free[seed]:
            continue
        group = [int(seed)]
        for cand in np.argsort(spread[seed], kind="stable"):
            if free[cand] and cand != seed and all(tied[cand, g] for g in group):
                group.append(int(cand))
        if len(group) >= 3:
            groups.append(sorted(group))
            free[group] = False
    return groups
