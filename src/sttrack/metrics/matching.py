"""The Waymo matching core (DESIGN §5), compiled with numba, swept over all score cutoffs at once.

Per frame and per score cutoff c (a pred takes part iff its score ≥ c):

1. every pair (gt, pred) of the mapping memory whose ids are both present and *can match* is kept;
2. the remaining gts and preds are matched by the Hungarian algorithm maximising the sum of IoU
   over the pairs that can match (pairs that cannot have weight 0 and are dropped if assigned).
   The maximum decomposes over the connected components of the can-match graph, so each
   component is solved alone; most are one gt and one pred and need no solver at all.
3. Mismatches: +1 for each matched gt whose memory holds another pred, +1 more when the matched
   pred was in memory with another gt absent from this frame (Waymo's GT eviction).
4. Memory stores every new pair, forgets gts whose pred was taken by another gt this frame, and
   keeps unmatched gts' pairs across gaps.

"Can match" is an edge flag computed by the caller: IoU ≥ threshold for MOTA, plus the velocity and
acceleration conditions for S-MOTA. The frames are walked once; the cutoffs are an inner loop with
one memory per cutoff, so the 101-cutoff sweep costs one pass of compiled code.

Accumulators are int64 counts, with real-valued sums in fixed point (:data:`FIXED_POINT` units),
so sums over segments are exact and independent of the order in which shards are merged.
"""

from __future__ import annotations

import numba
import numpy as np

from sttrack.geometry.iou import iou_3d_pair

FIXED_POINT = 1e9
"""Real-valued sums (1 − IoU, state errors) are accumulated as int64 multiples of 1 / FIXED_POINT."""

# Fields of the per-cutoff accumulator rows.
F_NUM_GT, F_MATCHES, F_FP, F_MISS, F_MISMATCH, F_SUM_1M_IOU = range(6)
F_BIN_COUNT = 6  # + speed bin (static, slow, fast)
F_ERR_SUM = 9  # + 3 * state (position, velocity, acceleration) + speed bin
F_LARGE = 18  # + 3 * state + speed bin
NUM_FIELDS = 27

NUM_STATES = 3
NUM_SPEED_BINS = 3


@numba.njit(cache=True)
def frame_edges(gt_off: np.ndarray, gt_boxes: np.ndarray, gt_corners: np.ndarray,
                pr_off: np.ndarray, pr_boxes: np.ndarray, pr_corners: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """All (gt, pred) pairs of each frame with 3D IoU > 0.

    A pair can overlap only if its BEV centres are within the sum of the boxes' circumscribed
    radii; the 3D IoU is computed for those pairs only. Per frame the preds are sorted by x, so
    each gt tests only the preds whose x lies within its radius plus the frame's largest pred
    radius (a binary search), not all preds of the frame.

    Args:
        gt_off: (F + 1,) frame f holds gt rows ``[gt_off[f], gt_off[f + 1])``.
        gt_boxes: (G, 7) boxes.
        gt_corners: (G, 4, 2) counter-clockwise BEV corners.
        pr_off: (F + 1,) frame offsets of the preds.
        pr_boxes: (P, 7) boxes.
        pr_corners: (P, 4, 2) corners.

    Returns:
        ``edge_off`` (F + 1,) frame offsets of the edges, ``edge_gt`` (E,) and ``edge_pr`` (E,)
        rows, ``edge_iou`` (E,); within a frame edges are sorted by gt row, then pred row.
    """
    n_frames = len(gt_off) - 1
    gt_r = 0.5 * np.sqrt(gt_boxes[:, 3] ** 2 + gt_boxes[:, 4] ** 2)
    pr_r = 0.5 * np.sqrt(pr_boxes[:, 3] ** 2 + pr_boxes[:, 4] ** 2)
    pr_x = pr_boxes[:, 0].copy()
    pr_y = pr_boxes[:, 1].copy()
    xs = np.empty(len(pr_r))  # the frame's pred x, sorted
    near = np.empty(len(pr_r), np.int64)  # one gt's candidate pred rows, ascending
    capacity = len(gt_r) + len(pr_r)  # > 0 wherever a frame has a pair; doubled when full
    cand_g = np.empty(capacity, np.int64)
    cand_p = np.empty(capacity, np.int64)
    iou = np.empty(capacity)
    edge_off = np.zeros(n_frames + 1, np.int64)
    k = 0
    for f in range(n_frames):
        p0 = pr_off[f]
        n_p = pr_off[f + 1] - p0
        if n_p == 0:
            edge_off[f + 1] = k
            continue
        order = np.argsort(pr_x[p0:p0 + n_p]) + p0
        r_max = 0.0
        for a in range(n_p):
            xs[a] = pr_x[order[a]]
            r_max = max(r_max, pr_r[order[a]])
        sorted_x = xs[:n_p]
        for i in range(gt_off[f], gt_off[f + 1]):
            gx = gt_boxes[i, 0]
            gy = gt_boxes[i, 1]
            # |dx| <= r_i + r_j <= reach for every pair passing the test below. No margin for
            # rounding: a pred that rounding puts outside the window has centres r_i + r_j apart
            # to within rounding, circumscribed circles that at most touch, and an IoU of 0.
            reach = gt_r[i] + r_max
            lo = np.searchsorted(sorted_x, gx - reach)
            hi = np.searchsorted(sorted_x, gx + reach, side="right")
            m = 0
            for a in range(lo, hi):
                j = order[a]
                dx = gx - pr_x[j]
                dy = gy - pr_y[j]
                rr = gt_r[i] + pr_r[j]
                if dx * dx + dy * dy <= rr * rr:
                    b = m  # insertion: candidates in ascending row order
                    while b > 0 and near[b - 1] > j:
                        near[b] = near[b - 1]
                        b -= 1
                    near[b] = j
                    m += 1
            for b in range(m):
                j = near[b]
                value = iou_3d_pair(gt_boxes[i], gt_corners[i], pr_boxes[j], pr_corners[j])
                if value <= 0.0:
                    continue
                if k == capacity:
                    capacity *= 2
                    cand_g = _grown(cand_g, k, capacity)
                    cand_p = _grown(cand_p, k, capacity)
                    iou = _grown(iou, k, capacity)
                cand_g[k] = i
                cand_p[k] = j
                iou[k] = value
                k += 1
        edge_off[f + 1] = k
    return edge_off, cand_g[:k].copy(), cand_p[:k].copy(), iou[:k].copy()


@numba.njit(cache=True)
def _grown(values: np.ndarray, n: int, capacity: int) -> np.ndarray:
    out = np.empty(capacity, values.dtype)
    out[:n] = values[:n]
    return out


@numba.njit(cache=True)
def lsa_min(cost: np.ndarray) -> np.ndarray:
    """Minimum-cost assignment of a dense (n, m) matrix with n ≤ m (shortest augmenting paths).

    Returns:
        (n,) the column assigned to each row.
    """
    n, m = cost.shape
    inf = np.inf
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    p = np.zeros(m + 1, np.int64)
    way = np.zeros(m + 1, np.int64)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv = np.full(m + 1, inf)
        used = np.zeros(m + 1, np.bool_)
        while True:
            used[j0] = True
            i0 = p[j0]
            delta = inf
            j1 = 0
            for j in range(1, m + 1):
                if not used[j]:
                    cur = cost[i0 - 1, j - 1] - u[i0] - v[j]
                    if cur < minv[j]:
                        minv[j] = cur
                        way[j] = j0
                    if minv[j] < delta:
                        delta = minv[j]
                        j1 = j
            for j in range(m + 1):
                if used[j]:
                    u[p[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while True:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
            if j0 == 0:
                break
    out = np.empty(n, np.int64)  # with n <= m every row is assigned
    for j in range(1, m + 1):
        if p[j] != 0:
            out[p[j] - 1] = j - 1
    return out


@numba.njit(cache=True)
def max_weight_matching(weights: np.ndarray) -> np.ndarray:
    """Assignment maximising the sum of positive weights of a dense (n, m) matrix.

    Returns:
        (n,) the column matched to each row, -1 where none (or where the weight is not positive).
    """
    n, m = weights.shape
    out = np.full(n, -1, np.int64)
    if n == 0 or m == 0:
        return out
    if n <= m:
        cols = lsa_min(-weights)
        for i in range(n):
            if weights[i, cols[i]] > 0.0:
                out[i] = cols[i]
    else:
        rows = lsa_min(-weights.T.copy())
        for j in range(m):
            if weights[rows[j], j] > 0.0:
                out[rows[j]] = j
    return out


@numba.njit(cache=True)
def _find(parent: np.ndarray, x: int) -> int:
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@numba.njit(cache=True)
def matching_workspace(n_rows: int, n_cols: int) -> np.ndarray:
    """Scratch memory for :func:`sparse_max_matching` on graphs of up to this many nodes."""
    n = n_rows + n_cols
    work = np.zeros(4 * n, np.int64)
    work[2 * n:3 * n] = -1  # local indices
    return work


@numba.njit(cache=True)
def sparse_max_matching(n_rows: int, n_cols: int, er: np.ndarray, ec: np.ndarray, ew: np.ndarray,
                        n_edges: int, match_col: np.ndarray, match_row: np.ndarray,
                        match_edge: np.ndarray, work: np.ndarray) -> None:
    """Maximum-weight matching on a sparse bipartite graph, one connected component at a time.

    Components made of a single edge (the common case) are matched directly; the others are
    solved by the Hungarian algorithm on their dense weight matrix.

    Args:
        n_rows: number of row nodes (local indices ``0..n_rows``).
        n_cols: number of column nodes.
        er: (≥ n_edges,) row of each edge.
        ec: (≥ n_edges,) column of each edge.
        ew: (≥ n_edges,) positive weight of each edge; at most one edge per (row, column).
        n_edges: how many edges of ``er/ec/ew`` are used.
        match_col: (n_rows,) out: matched column per row (only matched rows are written).
        match_row: (n_cols,) out: matched row per column.
        match_edge: (n_rows,) out: index of the matched edge per row.
        work: scratch from :func:`matching_workspace` (for at least as many nodes); it is
            returned in the state it was given.
    """
    n = n_rows + n_cols
    base = len(work) // 4
    # work layout: [0, base) degrees, [base, 2 base) union-find parents, [2 base, 3 base) local
    # indices (-1), [3 base, 4 base) done flags.
    for e in range(n_edges):
        work[er[e]] += 1
        work[n_rows + ec[e]] += 1
    n_complex = 0
    for e in range(n_edges):
        if work[er[e]] == 1 and work[n_rows + ec[e]] == 1:
            match_col[er[e]] = ec[e]
            match_row[ec[e]] = er[e]
            match_edge[er[e]] = e
        else:
            work[base + er[e]] = er[e]
            work[base + n_rows + ec[e]] = n_rows + ec[e]
            n_complex += 1
    if n_complex:
        parent = work[base:base + n]
        for e in range(n_edges):
            if work[er[e]] == 1 and work[n_rows + ec[e]] == 1:
                continue
            a = _find(parent, er[e])
            b = _find(parent, n_rows + ec[e])
            if a != b:
                parent[a] = b
        local = work[2 * base:2 * base + n]
        done = work[3 * base:3 * base + n]
        for e in range(n_edges):
            if work[er[e]] == 1 and work[n_rows + ec[e]] == 1:
                continue
            root = _find(parent, er[e])
            if done[root]:
                continue
            done[root] = 1
            n_r = 0
            n_c = 0
            for e2 in range(e, n_edges):
                if work[er[e2]] == 1 and work[n_rows + ec[e2]] == 1:
                    continue
                if _find(parent, er[e2]) != root:
                    continue
                if local[er[e2]] < 0:
                    local[er[e2]] = n_r
                    n_r += 1
                if local[n_rows + ec[e2]] < 0:
                    local[n_rows + ec[e2]] = n_c
                    n_c += 1
            rows = np.empty(n_r, np.int64)
            cols = np.empty(n_c, np.int64)
            w = np.zeros((n_r, n_c))
            eidx = np.empty((n_r, n_c), np.int64)  # read only where an edge is
            for e2 in range(e, n_edges):
                if work[er[e2]] == 1 and work[n_rows + ec[e2]] == 1:
                    continue
                if _find(parent, er[e2]) != root:
                    continue
                a = local[er[e2]]
                b = local[n_rows + ec[e2]]
                rows[a] = er[e2]
                cols[b] = ec[e2]
                w[a, b] = ew[e2]
                eidx[a, b] = e2
            assign = max_weight_matching(w)
            for a in range(n_r):
                if assign[a] >= 0:
                    r = rows[a]
                    c = cols[assign[a]]
                    match_col[r] = c
                    match_row[c] = r
                    match_edge[r] = eidx[a, assign[a]]
            for a in range(n_r):
                local[rows[a]] = -1
            for b in range(n_c):
                local[n_rows + cols[b]] = -1
        for e in range(n_edges):
            done[er[e]] = 0
            done[n_rows + ec[e]] = 0
    for e in range(n_edges):
        work[er[e]] = 0
        work[n_rows + ec[e]] = 0


@numba.njit(cache=True)
def max_frame_sizes(gt_off: np.ndarray, pr_off: np.ndarray, edge_off: np.ndarray,
                    n_frames: int) -> tuple[int, int, int]:
    """Largest per-frame gt, pred and edge counts (at least 1), to size per-frame buffers."""
    max_g = 1
    max_p = 1
    max_e = 1
    for f in range(n_frames):
        max_g = max(max_g, gt_off[f + 1] - gt_off[f])
        max_p = max(max_p, pr_off[f + 1] - pr_off[f])
        max_e = max(max_e, edge_off[f + 1] - edge_off[f])
    return max_g, max_p, max_e


@numba.njit(cache=True)
def sweep(gt_off: np.ndarray, gt_code: np.ndarray, gt_counts: np.ndarray, gt_bin: np.ndarray,
          n_gt_codes: int,
          pr_off: np.ndarray, pr_code: np.ndarray, pr_score: np.ndarray, n_pr_codes: int,
          edge_off: np.ndarray, edge_gt: np.ndarray, edge_pr: np.ndarray, edge_iou: np.ndarray,
          edge_ok: np.ndarray, edge_err: np.ndarray, edge_large: np.ndarray,
          cutoffs: np.ndarray, motmetrics_compat: bool = False) -> np.ndarray:
    """Waymo CLEAR-MOT counts of one segment and class at every score cutoff, in one pass.

    Per frame, the pairs that can match and the cutoffs at which each pred is used are found
    once. A pred is used at cutoff c iff its score is ≥ c and no earlier row of the frame with
    the same id has a score ≥ c (Waymo resolves duplicate ids after the score filter: the first
    row passing c wins, later ones are neither matched nor FPs), so each pred row is used at a
    contiguous range of cutoffs, ``[k_lo, k_hi]``, and the rows of one id have disjoint ranges.
    A pair that is the only can-match pair of both its gt and its pred (the common case) is
    matched at exactly the cutoffs its pred is used at, whatever the memory, so only its
    mismatch test and memory update run per cutoff, over contiguous memory; its other counts,
    like every pred's FP and every gt's miss, are added to all those cutoffs at once through
    difference arrays. The other pairs go through the full per-cutoff matching. Counts use the
    memory before the frame; it is updated afterwards.

    Args:
        gt_off: (F + 1,) frame offsets of the gt rows.
        gt_code: (G,) gt id as an integer code in ``[0, n_gt_codes)``.
        gt_counts: (G,) whether the gt is at or below the evaluated difficulty level (an
            unmatched gt above it is neither a miss nor counted).
        gt_bin: (G,) MOTP_S speed bin of the gt: 0 static, 1 slow, 2 fast.
        n_gt_codes: number of gt ids.
        pr_off: (F + 1,) frame offsets of the pred rows (in file order within a frame; an id
            may repeat within a frame, see above).
        pr_code: (P,) pred id codes in ``[0, n_pr_codes)``.
        pr_score: (P,) scores.
        n_pr_codes: number of pred ids.
        edge_off: (F + 1,) frame offsets of the edges (sorted by gt row within a frame).
        edge_gt: (E,) gt row of each edge.
        edge_pr: (E,) pred row.
        edge_iou: (E,) IoU.
        edge_ok: (E,) whether the pair can match.
        edge_err: (E, 3) position, velocity, acceleration errors in fixed point.
        edge_large: (E, 3) whether each error is a large error.
        cutoffs: (K,) increasing score cutoffs.
        motmetrics_compat: use py-motmetrics' CLEAR-MOT rules instead of Waymo's, for parity
            tests only: the memory is each gt's last matched pred and is never forgotten, no GT
            eviction is counted, and the Hungarian step maximises the number of matches first
            (then the sum of IoU).

    Returns:
        (K, NUM_FIELDS) int64 counts per cutoff (fields ``F_*``).
    """
    n_frames = len(gt_off) - 1
    n_cut = len(cutoffs)
    acc = np.zeros((n_cut, NUM_FIELDS), np.int64)
    diff = np.zeros((n_cut + 1, NUM_FIELDS), np.int64)  # diff[k] is added to cutoffs >= k
    gt_mem = np.full((n_gt_codes, n_cut), -1, np.int64)  # code-major: cutoffs contiguous
    pr_mem = np.full((n_pr_codes, n_cut), -1, np.int64)
    gt_present = np.zeros(n_gt_codes, np.bool_)
    pr_row_of = np.full(n_pr_codes, -1, np.int64)
    max_g, max_p, max_e = max_frame_sizes(gt_off, pr_off, edge_off, n_frames)
    m_col = np.full(max_g, -1, np.int64)
    m_row = np.full(max_p, -1, np.int64)
    m_edge = np.full(max_g, -1, np.int64)
    deg_g = np.zeros(max_g, np.int64)
    deg_p = np.zeros(max_p, np.int64)
    iso_e = np.empty(max_e, np.int64)  # frame-local edges matched at every cutoff <= their pred's
    cx_e = np.empty(max_e, np.int64)  # the other can-match edges (full per-cutoff matching)
    cx_g = np.empty(max_g, np.int64)  # local gts of those edges
    cx_first = np.empty(max_g + 1, np.int64)
    # Pairs matched by the full matching, per cutoff, until the memory update.
    cx_pairs = np.empty((n_cut, max_g), np.int64)
    cx_n = np.zeros(n_cut, np.int64)
    rem_r = np.empty(max_e, np.int64)
    rem_c = np.empty(max_e, np.int64)
    rem_w = np.empty(max_e)
    rem_e = np.empty(max_e, np.int64)
    loc_edge = np.full(max_g, -1, np.int64)
    work = matching_workspace(max_g, max_p)
    # Per frame-local pred row: the cutoff indices [k_lo, k_hi] at which it is used, the next
    # row of the frame with the same id (-1: none) and, for an id's first row, its last row and
    # the highest score of its rows so far.
    k_lo = np.empty(max_p, np.int64)
    k_hi = np.empty(max_p, np.int64)
    next_same = np.empty(max_p, np.int64)
    last_same = np.empty(max_p, np.int64)
    max_same = np.empty(max_p)
    for f in range(n_frames):
        g0 = gt_off[f]
        ng = gt_off[f + 1] - g0
        p0 = pr_off[f]
        npr = pr_off[f + 1] - p0
        e0 = edge_off[f]
        ne = edge_off[f + 1] - e0
        n_counted = 0
        for i in range(ng):
            gt_present[gt_code[g0 + i]] = True
            if gt_counts[g0 + i]:
                n_counted += 1
        diff[0, F_NUM_GT] += n_counted
        diff[0, F_MISS] += n_counted
        # The cutoffs at which each pred is used; every used pred is an FP until matched.
        for j in range(npr):
            pc = pr_code[p0 + j]
            score = pr_score[p0 + j]
            k_hi[j] = np.searchsorted(cutoffs, score, side="right") - 1
            next_same[j] = -1
            head = pr_row_of[pc]
            if head < 0:
                pr_row_of[pc] = p0 + j
                k_lo[j] = 0
                last_same[j] = j
                max_same[j] = score
            else:
                h = head - p0
                # Used only at the cutoffs above every earlier row's score.
                k_lo[j] = np.searchsorted(cutoffs, max_same[h], side="right")
                max_same[h] = max(max_same[h], score)
                next_same[last_same[h]] = j
                last_same[h] = j
            if k_lo[j] <= k_hi[j]:
                diff[k_lo[j], F_FP] += 1
                diff[k_hi[j] + 1, F_FP] -= 1
        # Split the can-match edges into isolated pairs and the rest.
        for e in range(ne):
            if edge_ok[e0 + e]:
                deg_g[edge_gt[e0 + e] - g0] += 1
                deg_p[edge_pr[e0 + e] - p0] += 1
        n_iso = 0
        n_cx = 0
        n_cxg = 0
        for e in range(ne):
            ge = e0 + e
            if not edge_ok[ge]:
                continue
            i = edge_gt[ge] - g0
            j = edge_pr[ge] - p0
            if deg_g[i] == 1 and deg_p[j] == 1:
                if k_lo[j] <= k_hi[j]:
                    iso_e[n_iso] = e
                    n_iso += 1
            else:
                if n_cxg == 0 or cx_g[n_cxg - 1] != i:
                    cx_g[n_cxg] = i
                    cx_first[n_cxg] = n_cx
                    n_cxg += 1
                cx_e[n_cx] = e
                n_cx += 1
        cx_first[n_cxg] = n_cx
        for e in range(ne):
            if edge_ok[e0 + e]:
                deg_g[edge_gt[e0 + e] - g0] = 0
                deg_p[edge_pr[e0 + e] - p0] = 0
        # Isolated pairs: counts over all their cutoffs at once, mismatches per cutoff.
        for t in range(n_iso):
            ge = e0 + iso_e[t]
            r = edge_gt[ge]
            lo = k_lo[edge_pr[ge] - p0]
            hi = k_hi[edge_pr[ge] - p0]
            gc = gt_code[r]
            pc = pr_code[edge_pr[ge]]
            b = gt_bin[r]
            _add_match(diff, lo, 1, gt_counts[r], b, edge_iou[ge], edge_err, edge_large, ge)
            _add_match(diff, hi + 1, -1, gt_counts[r], b, edge_iou[ge], edge_err, edge_large, ge)
            gm = gt_mem[gc]
            pm = pr_mem[pc]
            for k in range(lo, hi + 1):
                if gm[k] >= 0 and gm[k] != pc:
                    acc[k, F_MISMATCH] += 1
                og = pm[k]
                if og >= 0 and og != gc and not gt_present[og] and not motmetrics_compat:
                    acc[k, F_MISMATCH] += 1
        # The other pairs: the full matching at each cutoff.
        if n_cx:
            for k in range(n_cut):
                cx_n[k] = 0
                # 1. Keep pairs of the memory whose ids are present and can match.
                for q in range(n_cxg):
                    i = cx_g[q]
                    pc = gt_mem[gt_code[g0 + i], k]
                    if pc < 0 or pr_row_of[pc] < 0:
                        continue
                    jj = pr_row_of[pc] - p0  # the row of that id used at this cutoff, if any
                    while jj >= 0 and not k_lo[jj] <= k <= k_hi[jj]:
                        jj = next_same[jj]
                    if jj < 0 or m_row[jj] >= 0:
                        continue
                    prow = p0 + jj
                    for t in range(cx_first[q], cx_first[q + 1]):
                        e = cx_e[t]
                        if edge_pr[e0 + e] == prow:
                            m_col[i] = prow - p0
                            m_row[prow - p0] = i
                            m_edge[i] = e
                            break
                # 2. Hungarian on the remaining pairs that can match.
                n_rem = 0
                for t in range(n_cx):
                    e = cx_e[t]
                    ge = e0 + e
                    i = edge_gt[ge] - g0
                    j = edge_pr[ge] - p0
                    if m_col[i] >= 0 or m_row[j] >= 0 or not k_lo[j] <= k <= k_hi[j]:
                        continue
                    rem_r[n_rem] = i
                    rem_c[n_rem] = j
                    rem_w[n_rem] = edge_iou[ge] + (1e3 if motmetrics_compat else 0.0)
                    rem_e[n_rem] = e
                    n_rem += 1
                if n_rem:
                    sparse_max_matching(ng, npr, rem_r, rem_c, rem_w, n_rem, m_col, m_row,
                                        loc_edge, work)
                    for t in range(n_rem):
                        i = rem_r[t]
                        if loc_edge[i] >= 0:
                            m_edge[i] = rem_e[loc_edge[i]]
                            loc_edge[i] = -1
                # 3. Count, with mismatches against the memory before this frame.
                for q in range(n_cxg):
                    i = cx_g[q]
                    if m_col[i] < 0:
                        continue
                    r = g0 + i
                    ge = e0 + m_edge[i]
                    gc = gt_code[r]
                    pc = pr_code[p0 + m_col[i]]
                    _add_match(acc, k, 1, gt_counts[r], gt_bin[r], edge_iou[ge], edge_err,
                               edge_large, ge)
                    if gt_mem[gc, k] >= 0 and gt_mem[gc, k] != pc:
                        acc[k, F_MISMATCH] += 1
                    og = pr_mem[pc, k]
                    if og >= 0 and og != gc and not gt_present[og] and not motmetrics_compat:
                        acc[k, F_MISMATCH] += 1
                    cx_pairs[k, cx_n[k]] = i * max_p + m_col[i]
                    cx_n[k] += 1
                for q in range(cx_n[k]):
                    i = cx_pairs[k, q] // max_p
                    m_row[m_col[i]] = -1
                    m_col[i] = -1
                    m_edge[i] = -1
        # 4. Update the memory with every cutoff's new pairs.
        for t in range(n_iso):
            ge = e0 + iso_e[t]
            gc = gt_code[edge_gt[ge]]
            pc = pr_code[edge_pr[ge]]
            for k in range(k_lo[edge_pr[ge] - p0], k_hi[edge_pr[ge] - p0] + 1):
                _remember(gt_mem, pr_mem, gc, pc, k, motmetrics_compat)
        if n_cx:
            for k in range(n_cut):
                for q in range(cx_n[k]):
                    i = cx_pairs[k, q] // max_p
                    j = cx_pairs[k, q] % max_p
                    _remember(gt_mem, pr_mem, gt_code[g0 + i], pr_code[p0 + j], k,
                              motmetrics_compat)
        for i in range(ng):
            gt_present[gt_code[g0 + i]] = False
        for j in range(npr):
            pr_row_of[pr_code[p0 + j]] = -1
    running = np.zeros(NUM_FIELDS, np.int64)
    for k in range(n_cut):
        running += diff[k]
        acc[k] += running
    return acc


@numba.njit(cache=True, inline="always")
def _add_match(acc: np.ndarray, k: int, sign: int, counted: bool, speed_bin: int, iou: float,
               edge_err: np.ndarray, edge_large: np.ndarray, ge: int) -> None:
    """Adds (sign = 1) or removes (-1) one matched pair's contribution at row k of ``acc``."""
    acc[k, F_MATCHES] += sign
    acc[k, F_FP] -= sign
    if counted:
        acc[k, F_MISS] -= sign
    else:
        acc[k, F_NUM_GT] += sign
    acc[k, F_SUM_1M_IOU] += sign * np.int64(np.round((1.0 - iou) * FIXED_POINT))
    acc[k, F_BIN_COUNT + speed_bin] += sign
    for s in range(NUM_STATES):
        acc[k, F_ERR_SUM + 3 * s + speed_bin] += sign * edge_err[ge, s]
        if edge_large[ge, s]:
            acc[k, F_LARGE + 3 * s + speed_bin] += sign


@numba.njit(cache=True, inline="always")
def _remember(gt_mem: np.ndarray, pr_mem: np.ndarray, gc: int, pc: int, k: int,
              motmetrics_compat: bool) -> None:
    """Stores the pair (gc, pc) matched at cutoff k; forgets the pairs it replaces."""
    if motmetrics_compat:
        gt_mem[gc, k] = pc
        return
    og = pr_mem[pc, k]
    if og >= 0 and og != gc:
        gt_mem[og, k] = -1
    old = gt_mem[gc, k]
    if old >= 0 and old != pc and pr_mem[old, k] == gc:
        pr_mem[old, k] = -1
    gt_mem[gc, k] = pc
    pr_mem[pc, k] = gc
