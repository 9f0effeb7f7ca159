"""Renumbering the particles in the order of their grid cell, for memory locality (plain numpy).

A flowing bed scatters neighbours in memory: slots freed at the outlet are refilled at the top,
so the partners of a particle end up anywhere in the arrays (LAMMPS sorts its atoms by bin for the
same reason, ``atom_modify sort``). After the sort the active particles hold slots ``0 .. n−1`` in
the order of their cell (x fastest, as the neighbour sweep visits the cells; ties by old slot),
and the free slots follow.

Contact histories move with their pairs. A pair is held by its owner, the lower slot; a pair whose
owner changes is held by the other partner with its springs negated (the partner feels −ft, −mr).
"""

import numpy as np


def cell_order(active: np.ndarray, position: np.ndarray, lo: np.ndarray, cell_size: float,
               dims: np.ndarray) -> np.ndarray:
    """The permutation that sorts the slots by grid cell, inactive slots last.

    Returns ``perm``: new slot ``k`` takes the particle of slot ``perm[k]``.
    """
    cap = len(active)
    cell = np.clip(np.floor((position - lo) / cell_size), 0, dims - 1).astype(np.int64)
    cell_id = np.where(active, cell[:, 0] + dims[0] * (cell[:, 1] + dims[1] * cell[:, 2]), np.iinfo(np.int64).max)
    return np.lexsort((np.arange(cap), cell_id))


def inverse(perm: np.ndarray) -> np.ndarray:
    """``new_slot[old] = new`` for a permutation ``perm[new] = old``."""
    new_slot = np.empty(len(perm), np.int64)
    new_slot[perm] = np.arange(len(perm))
    return new_slot


def renumber_rows(rows: dict, active: np.ndarray, new_slot: np.ndarray, n_active: int) -> tuple:
    """The pool's rows (``start``, ``key``, ``ft``, ``mr`` of the owners ``0 .. len(start)-2``) after
    renumbering: (start, key, ft, mr) for the owners ``0 .. n_active-1``, each row's walls (negative
    keys) first and its partners by slot. Entries of removed particles are dropped."""
    start_old = rows["start"]
    owner = np.repeat(np.arange(len(start_old) - 1), np.diff(start_old))
    key = rows["key"].astype(np.int64)
    ft, mr = rows["ft"].copy(), rows["mr"].copy()
    partner = key >= 0
    keep = active[owner] & (~partner | active[np.where(partner, key, 0)])
    owner, key, ft, mr, partner = owner[keep], key[keep], ft[keep], mr[keep], partner[keep]
    new_owner = new_slot[owner]
    new_key = np.where(partner, new_slot[np.where(partner, key, 0)], key)
    flip = partner & (new_key < new_owner)
    new_owner[flip], new_key[flip] = new_key[flip], new_owner[flip]
    ft[flip] *= -1
    mr[flip] *= -1
    order = np.lexsort((new_key, new_owner))  # rows: walls (negative keys) first, partners by id
    start = np.zeros(n_active + 1, np.int64)
    np.cumsum(np.bincount(new_owner, minlength=n_active)[:n_active], out=start[1:])
    return start.astype(np.int32), new_key[order].astype(np.int32), ft[order], mr[order]
