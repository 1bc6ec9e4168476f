"""The summary a fitted mixture keeps of its data: the rows' cells agglomerated by Ward's criterion in time bins
(:func:`summarise`), which the incremental EM revisits (:mod:`lfd.models.incremental`).

Apart from :mod:`lfd.models.mixture`, which only holds a summary (loaded, or made on first use by what the
estimator registered with :meth:`~lfd.models.mixture.Mixture.defer_summary`): the agglomeration needs scipy's
Ward linkage (scipy.cluster, half a second of imports), which a process that loads and queries models never runs.
"""

from __future__ import annotations

import numpy as np
from scipy.cluster.hierarchy import linkage

from lfd.models.mixture import SUMMARY_BINS, SUMMARY_CELLS_PER_BIN, SufficientStatistics

#: Up to this many cells in the fullest bin, :func:`summarise` merges all bins at once in padded arrays (a fit on
#: tens of demos: 20 rows a bin for 10 demos of 200 samples); beyond, bin by bin with scipy's Ward linkage, whose
#: fixed cost per call (~0.4 ms) is then small beside the work.
WARD_PADDED_WIDTH = 40


def summarise(
    cells: SufficientStatistics,
    time_column: int | None,
    t_range,
    n_bins: int = SUMMARY_BINS,
    cells_per_bin: int = SUMMARY_CELLS_PER_BIN,
) -> SufficientStatistics:
    """The summary a model keeps of its data: in every time bin, the cells agglomerated by Ward's criterion until
    at most ``cells_per_bin`` remain.

    The incremental EM gives every cell's rows one posterior, so what a summary loses is the scatter inside its
    cells. Ward's criterion merges, among the cells of one bin, the pair whose union adds the least scatter,
    n_a n_b / (n_a + n_b) |m_a - m_b|^2 on data standardised by the cells' overall standard deviation -- the
    compressed sub-clusters of Bradley, Fayyad & Reina 1998 (BIRCH's clustering features), cut by time. The cells
    depend on the data alone, not on a model, so a cell formed early never lumps rows that a later model would
    tell apart more than any other two nearby rows. Up to ``cells_per_bin`` rows per bin nothing is merged (the
    summary holds the rows themselves: n_samples = n_bins and at most that many demos); beyond, the closest rows
    share a cell.

    Parameters
    ----------
    cells : SufficientStatistics
        C groups of rows (single rows: :meth:`SufficientStatistics.of_rows`).
    time_column : int or None
        Index of ``t``; without one every cell falls in one bin.
    t_range : (float, float)
        Span [s] cut into ``n_bins`` equal bins; means outside it fall in the end bins.
    cells_per_bin : int

    Returns
    -------
    SufficientStatistics
        At most n_bins x cells_per_bin cells, ordered by bin; empty ones are left out.
    """
    cells = cells.select(cells.counts > 1e-12 * max(cells.total, 1e-300))
    if cells.n_groups == 0:
        return cells
    if time_column is None:
        bins = np.zeros(cells.n_groups, dtype=int)
    else:
        lo, hi = float(t_range[0]), float(t_range[1])
        frac = (cells.means[:, time_column] - lo) / (hi - lo if hi > lo else 1.0)
        bins = np.clip((frac * n_bins).astype(int), 0, n_bins - 1)
    n, s = cells.total, cells.sums.sum(axis=0)
    var = np.diagonal(cells.outer.sum(axis=0)) / n - (s / n) ** 2
    scale = np.sqrt(np.maximum(var, 0.0))
    scale = np.where(scale > 1e-12 * max(scale.max(), 1e-300), scale, 1.0)
    widest = np.bincount(bins).max()
    if np.all(cells.counts == 1.0) and widest > WARD_PADDED_WIDTH:
        labels = _ward_labels_of_rows(cells.sums / scale, bins, cells_per_bin)
    else:
        labels = _ward_labels(cells.counts, cells.means / scale, bins, cells_per_bin)
    return cells.grouped(labels)


def _ward_labels_of_rows(Z: np.ndarray, bins: np.ndarray, cap: int) -> np.ndarray:
    """:func:`_ward_labels` for rows of count 1, by scipy's Ward linkage (nearest-neighbour chain, O(n^2) per bin
    in C): the same merges, fast enough for a fit on all the demos (200 rows per bin). The tree is cut after its
    first n - cap merges (what ``fcluster(..., "maxclust")`` does, at a third of its cost)."""

    labels = np.arange(len(Z))
    for b in np.flatnonzero(np.bincount(bins) > cap):
        idx = np.flatnonzero(bins == b)
        n = len(idx)
        merges = linkage(Z[idx], method="ward")[: n - cap, :2].astype(int)
        parent = np.arange(2 * n - 1)
        parent[merges[:, 0]] = parent[merges[:, 1]] = n + np.arange(n - cap)
        root = parent[:n]
        while True:  # pointer jumping up the merge tree
            up = parent[root]
            if np.array_equal(up, root):
                break
            root = up
        labels[idx] = idx[np.unique(root, return_inverse=True)[1]]
    return labels


def _ward_labels(counts: np.ndarray, Z: np.ndarray, bins: np.ndarray, cap: int) -> np.ndarray:
    """Labels (C,) grouping the weighted points ``Z`` (C, D) so that no bin has more than ``cap`` groups: greedy
    agglomeration, the pair of least Ward cost n_a n_b / (n_a + n_b) |z_a - z_b|^2 of every over-full bin merged
    at every step, all bins at once (padded to the fullest one)."""
    c = len(counts)
    labels = np.arange(c)
    size = np.bincount(bins)
    full = np.flatnonzero(size > cap)
    if not full.size:
        return labels
    width = int(size[full].max())
    slot = np.full((len(full), width), -1)
    position = np.full(len(size), -1)
    position[full] = np.arange(len(full))
    idx = np.flatnonzero(position[bins] >= 0)  # the points of over-full bins, in order
    row = position[bins[idx]]
    order = np.argsort(row, kind="stable")  # by bin, each bin's points in their order
    idx, row = idx[order], row[order]
    starts = np.concatenate([[0], np.cumsum(size[full])[:-1]])
    slot[row, np.arange(len(idx)) - starts[row]] = idx
    valid = slot >= 0
    n = np.where(valid, counts[np.maximum(slot, 0)], 0.0)
    z = np.where(valid[..., None], Z[np.maximum(slot, 0)], 0.0)

    def cost(za, na, zb, nb):
        diff = za - zb
        with np.errstate(invalid="ignore", divide="ignore"):
            return na * nb / (na + nb) * np.einsum("...d,...d->...", diff, diff)

    d = cost(z[:, :, None], n[:, :, None], z[:, None, :], n[:, None, :])
    alive = valid.copy()
    d[~(alive[:, :, None] & alive[:, None, :])] = np.inf
    diag = np.arange(width)
    d[:, diag, diag] = np.inf
    remaining = size[full].copy()
    flat_d = d.reshape(len(full), -1)
    every_row = np.arange(len(full))
    while True:
        active = np.flatnonzero(remaining > cap)
        if not active.size:
            break
        every = active.size == len(full)  # most steps: no bin done yet, no copies of the distances
        rows = every_row[: active.size]
        q, r = np.divmod((flat_d if every else flat_d[active]).argmin(axis=1), width)
        i, j = np.minimum(q, r), np.maximum(q, r)
        ni, nj = n[active, i], n[active, j]
        nn = ni + nj
        z[active, i] = (ni[:, None] * z[active, i] + nj[:, None] * z[active, j]) / nn[:, None]
        n[active, i] = nn
        n[active, j] = 0.0
        alive[active, j] = False
        labels[slot[active, j]] = slot[active, i]  # a forest: every merged point points at its survivor
        za, na = (z, n) if every else (z[active], n[active])
        diff = za - z[active, i][:, None, :]
        new = nn[:, None] * na / (nn[:, None] + na) * np.einsum("bwd,bwd->bw", diff, diff)  # cost(), n_i > 0
        new[~(alive if every else alive[active])] = np.inf
        new[rows, i] = np.inf
        d[active, i, :] = new
        d[active, :, i] = new
        d[active, j, :] = np.inf
        d[active, :, j] = np.inf
        remaining[active] -= 1
    while True:  # pointer jumping to the roots
        root = labels[labels]
        if np.array_equal(root, labels):
            return labels
        labels = root


def summarise_rows(X: np.ndarray, time_column: int | None, t_range, n_bins: int) -> SufficientStatistics:
    """:func:`summarise` of the rows ``X`` (N, D), each a cell of its own (what an estimator defers with
    :meth:`~lfd.models.mixture.Mixture.defer_summary` after a fit)."""
    return summarise(SufficientStatistics.of_rows(X), time_column, t_range, n_bins)
