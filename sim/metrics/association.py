"""Data association against the true landmark ids: which observations each estimated landmark explains."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike



# ---------------------------------------------------------- data association
@dataclass(frozen=True, eq=False)
class AssociationMetrics:
    """How a filter associated observations, against the true landmark ids.

    Every map slot the filter used is labelled with the true landmark that
    most of its observations came from (clutter counts as a label of its
    own); the slot with the most observations of a landmark is that
    landmark's *primary* slot.

    Attributes
    ----------
    n_observations : int
        Observations of real landmarks (true id >= 0).
    correct : float
        Fraction of them given to the primary slot of their landmark.
    wrong : float
        Fraction given to a slot labelled with another landmark (or clutter).
    false_new : float
        Fraction given to a duplicate slot of their own landmark (a new
        landmark where the existing one should have been used).
    n_clutter, clutter_absorbed : int, float
        Clutter observations, and the fraction of them merged into a slot
        labelled with a real landmark.
    n_duplicates : int
        Slots that duplicate a landmark's primary slot (missed merges).
    n_merged : int
        Slots that took observations of two or more real landmarks.
    """

    n_observations: int
    correct: float
    wrong: float
    false_new: float
    n_clutter: int
    clutter_absorbed: float
    n_duplicates: int
    n_merged: int


def association_metrics(true_id: ArrayLike, slot: ArrayLike) -> AssociationMetrics:
    """Score associations ``slot (K,)`` of observations with true ids ``true_id (K,)`` (-1 clutter).

    Slots are the filter's own landmark numbers (any integers); ``slot < 0``
    means the observation was not associated at all (counted as wrong).
    """
    tid = np.asarray(true_id).astype(np.int64).reshape(-1)
    sl = np.asarray(slot).astype(np.int64).reshape(-1)
    if tid.shape != sl.shape:
        raise ValueError(f"true_id and slot must have the same length, got {tid.shape} and {sl.shape}")
    used = sl >= 0
    pairs, counts = np.unique(np.stack([sl[used], tid[used]], axis=1), axis=0, return_counts=True) if used.any() else (np.zeros((0, 2), np.int64), np.zeros(0, np.int64))
    label: dict[int, int] = {}
    best_count: dict[int, int] = {}
    for (s, t), c in zip(pairs.tolist(), counts.tolist()):
        if c > best_count.get(s, -1):
            label[s], best_count[s] = t, c
    primary: dict[int, tuple[int, int]] = {}
    for (s, t), c in zip(pairs.tolist(), counts.tolist()):
        if t >= 0 and label[s] == t and c > primary.get(t, (-1, -1))[1]:
            primary[t] = (s, c)
    real = tid >= 0
    n = int(real.sum())
    lab = np.array([label.get(s, -2) for s in sl.tolist()], dtype=np.int64)
    prim = np.array([primary.get(t, (-9, 0))[0] for t in tid.tolist()], dtype=np.int64)
    correct = real & used & (sl == prim)
    false_new = real & used & (lab == tid) & (sl != prim)
    wrong = real & ~correct & ~false_new
    clutter = ~real
    real_ids_per_slot: dict[int, set[int]] = {}
    for s, t in pairs.tolist():
        if t >= 0:
            real_ids_per_slot.setdefault(s, set()).add(t)
    duplicates = sum(1 for s, t in label.items() if t >= 0 and primary.get(t, (None,))[0] != s)
    return AssociationMetrics(
        n_observations=n,
        correct=float(correct.sum() / n) if n else float("nan"),
        wrong=float(wrong.sum() / n) if n else float("nan"),
        false_new=float(false_new.sum() / n) if n else float("nan"),
        n_clutter=int(clutter.sum()),
        clutter_absorbed=float(np.mean(lab[clutter] >= 0)) if clutter.any() else float("nan"),
        n_duplicates=int(duplicates),
        n_merged=int(sum(1 for ids in real_ids_per_slot.values() if len(ids) > 1)),
    )
