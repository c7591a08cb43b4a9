"""Compiled kernels of encoding.py: all sensors' encodings of a step filled in one call instead of many numpy calls.

The env encodes every sensor's observation at every step; in numpy that was
a handful of small calls per sensor (a distance, a sort, a gather, a
mask), which cost more than the arithmetic. The distances that order the
targets are numpy's: the same subtraction and `np.hypot` (numba's is the C
library's `hypot`, as numpy's is); the order is that of
`np.argsort(distances, kind='stable')` (NaN last, ties in row order); the
slots hold the very numbers of the rows. tests/test_kernels.py checks the
encodings against that numpy code.
"""

import numpy as np

from .jit import njit

#: The columns of `layout`: where each part of an encoding starts in its row, and the number of target slots.
POSITION, N_TARGETS, TARGETS, TARGET_MASK, PEERS, PEER_MASK, SLOTS = range(7)


@njit
def sorts_after(a, b):
    """`a` comes after `b` in numpy's sort order: greater, or NaN where `b` is not."""
    return a > b or (a != a and b == b)


@njit
def nearest_slots(out, r, slots_at, mask_at, n_slots, x, y, rows, select, distances, order):
    """Row r of `out`: x, y, vx, vy of the selected rows, nearest (x, y) first, from `slots_at`, and a 1 each from
    `mask_at`.

    `select` is one sensor's (N,) row; `distances` and `order` are scratch
    of N. An insertion sort keeps equal distances in row order, as a stable
    argsort does. Returns how many rows were selected (more than the slots
    may be).
    """
    m = 0
    for j in range(rows.shape[0]):
        if select[j]:
            distances[j] = np.hypot(rows[j, 1] - x, rows[j, 2] - y)
            k = m
            while k > 0 and sorts_after(distances[order[k - 1]], distances[j]):
                order[k] = order[k - 1]
                k -= 1
            order[k] = j
            m += 1
    for s in range(min(m, n_slots)):
        for c in range(4):
            out[r, slots_at + 4 * s + c] = rows[order[s], 1 + c]
        out[r, mask_at + s] = 1.0
    return m


@njit
def encode(out, layout, first, positions, rows, select, sent_positions, sent):
    """Fill the rows of `out` (zeros): row r is sensor `first + r` at `positions[r]`, seeing the rows j of `rows`
    with `select[r, j]`; its peers are the sensors j with `sent[j]`, at `sent_positions[j]`.

    Writes the position, the target count, the target slots and mask, and
    the peers' positions and mask (slot of peer j: j, less one past the
    sensor itself); `layout` says where (its columns are POSITION ...).
    """
    distances, order = np.empty(rows.shape[0]), np.empty(rows.shape[0], dtype=np.int64)
    for r in range(out.shape[0]):
        x, y = positions[r, 0], positions[r, 1]
        out[r, layout[POSITION]], out[r, layout[POSITION] + 1] = x, y
        m = nearest_slots(out, r, layout[TARGETS], layout[TARGET_MASK], layout[SLOTS], x, y, rows, select[r], distances,
                          order)
        out[r, layout[N_TARGETS]] = m
        me = first + r
        for j in range(sent.shape[0]):
            if sent[j] and j != me:
                slot = j - (j > me)
                out[r, layout[PEERS] + 2 * slot] = sent_positions[j, 0]
                out[r, layout[PEERS] + 2 * slot + 1] = sent_positions[j, 1]
                out[r, layout[PEER_MASK] + slot] = 1.0


@njit
def peer_target_slots(out, r, slots_at, mask_at, n_slots, x, y, rows):
    """Row r's slots of the peers' targets: every row of `rows`, nearest (x, y) first."""
    n = rows.shape[0]
    nearest_slots(out, r, slots_at, mask_at, n_slots, x, y, rows, np.ones(n, dtype=np.bool_), np.empty(n),
                  np.empty(n, dtype=np.int64))
