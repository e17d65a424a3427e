"""Per-particle landmark maps: the storage behind FastSLAM's Rao-Blackwellization.

Every particle carries its own map of small landmark EKFs. A map backend
(:class:`MapBackend`) stores all ``M`` maps at once and offers the few
operations the filter needs: read some slots of every map (``gather``), write
them back (``scatter``, in place: the filter owns its map), delete landmarks
(``remove``), and the maps of a resampled particle set (``take``: a new,
independent backend, so changing one copy never changes another).

:class:`DenseMap` keeps arrays ``mu (M, N, 2)``, ``Sigma (M, N, 2, 2)`` and
``exists (M, N)``: simple and fast for tens of landmarks, but resampling copies
all ``M N`` landmarks. :class:`solutions.tree.TreeMap` (lesson 2) shares
persistent trees between the particles instead: ``O(M log N)`` per update and
``O(M)`` per resampling. Both give the filter the same estimates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Self, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["MapBackend", "DenseMap"]


@runtime_checkable
class MapBackend(Protocol):
    """What the FastSLAM filter needs of the storage of its ``M`` particles' landmark maps.

    A map has ``capacity`` slots per particle; slot ``n`` of particle ``m``
    holds a landmark (mean, covariance, existence log-odds) or nothing. Slot
    arguments are ``(K,)`` (the same slots in every particle) or ``(M, K)``
    (each particle its own), all in ``0 .. capacity - 1``.
    """

    @classmethod
    def empty(cls, n_particles: int, capacity: int = 16) -> Self:
        """``n_particles`` empty maps with room for at least ``capacity`` slots."""
        ...

    @property
    def n_particles(self) -> int:
        """``M``, the number of maps."""
        ...

    @property
    def capacity(self) -> int:
        """Slots per map: every slot argument is below this."""
        ...

    def reserve(self, capacity: int) -> None:
        """Make room for at least ``capacity`` slots; every slot keeps its landmark."""
        ...

    def gather(self, slots: NDArray[np.intp]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """The landmarks at ``slots`` of every particle.

        Parameters
        ----------
        slots : (K,) or (M, K) int

        Returns
        -------
        mu : (M, K, 2) float, [m]
        Sigma : (M, K, 2, 2) float, [m^2]
        exists : (M, K) bool
            Copies: changing them changes no map. Where a slot is empty, ``mu`` and ``Sigma`` are arbitrary.
        """
        ...

    def gather_odds(self, slots: NDArray[np.intp]) -> NDArray[np.float64]:
        """Existence log-odds at ``slots`` ((K,) or (M, K)), ``(M, K)``; 0 where a slot is empty."""
        ...

    def all_landmarks(self) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Every slot's mean ``(M, capacity, 2)`` [m] and existence flag ``(M, capacity)`` (read only)."""
        ...

    def scatter(
        self,
        slots: NDArray[np.intp],
        mu: NDArray[np.float64],
        Sigma: NDArray[np.float64],
        mask: NDArray[np.bool_] | None = None,
        odds: NDArray[np.float64] | None = None,
    ) -> None:
        """Write landmarks into ``slots`` in place; they exist afterwards.

        Parameters
        ----------
        slots : (K,) or (M, K) int
            No written slot may repeat within one particle (masked-out entries may repeat any slot).
        mu : (M, K, 2) float, [m]
        Sigma : (M, K, 2, 2) float, [m^2]
        mask : (M, K) bool or None
            Only entries where ``mask`` is true are written; the others are untouched.
        odds : (M, K) float or None
            Existence log-odds to store; ``None`` keeps each slot's value (0 for a new landmark).
        """
        ...

    def remove(self, slots: NDArray[np.intp], mask: NDArray[np.bool_]) -> None:
        """Delete the landmarks at ``slots`` ((K,) or (M, K)) where ``mask (M, K)`` is true, in place."""
        ...

    def take(self, idx: NDArray[np.intp]) -> Self:
        """The maps of particles ``idx (M',)``: a new backend that later writes to either one leave unchanged."""
        ...

    def particle(self, i: int) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
        """Particle ``i``'s landmarks: slots ``(N,)`` in increasing order, means ``(N, 2)``, covariances ``(N, 2, 2)``."""
        ...

    def nbytes(self) -> int:
        """Memory the maps occupy [bytes]."""
        ...


@dataclass(eq=False)
class DenseMap:
    """All particles' landmark maps as dense arrays with an explicit existence mask (a :class:`MapBackend`).

    Attributes
    ----------
    mu : (M, N, 2) float, [m]
    Sigma : (M, N, 2, 2) float, [m^2]
    exists : (M, N) bool
        Whether slot ``n`` holds a landmark in particle ``m``'s map.
    odds : (M, N) float
        Existence log-odds of each landmark (used with unknown data association).
    """

    mu: NDArray[np.float64]
    Sigma: NDArray[np.float64]
    exists: NDArray[np.bool_]
    odds: NDArray[np.float64]

    @classmethod
    def empty(cls, n_particles: int, capacity: int = 16) -> "DenseMap":
        """A map of ``n_particles`` empty maps with room for ``capacity`` landmarks."""
        M, N = int(n_particles), int(capacity)
        return cls(np.zeros((M, N, 2)), np.zeros((M, N, 2, 2)), np.zeros((M, N), dtype=bool), np.zeros((M, N)))

    @property
    def n_particles(self) -> int:
        return int(self.mu.shape[0])

    @property
    def capacity(self) -> int:
        return int(self.mu.shape[1])

    def reserve(self, capacity: int) -> None:
        """Make room for at least ``capacity`` slots (grows geometrically)."""
        if capacity <= self.capacity:
            return
        N = max(int(capacity), 2 * self.capacity)
        M, old = self.n_particles, self.capacity
        grown = DenseMap.empty(M, N)
        grown.mu[:, :old], grown.Sigma[:, :old], grown.exists[:, :old], grown.odds[:, :old] = self.mu, self.Sigma, self.exists, self.odds
        self.mu, self.Sigma, self.exists, self.odds = grown.mu, grown.Sigma, grown.exists, grown.odds

    def gather(self, slots: NDArray[np.intp]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Landmarks at ``slots`` of every particle.

        Parameters
        ----------
        slots : (K,) int (the same slots in every particle) or (M, K) int

        Returns
        -------
        mu (M, K, 2), Sigma (M, K, 2, 2), exists (M, K): copies.
        """
        rows = self._rows()
        return self.mu[rows, slots], self.Sigma[rows, slots], self.exists[rows, slots]

    def all_landmarks(self) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Every slot's mean and existence flag, ``(M, N, 2)`` and ``(M, N)`` (views)."""
        return self.mu, self.exists

    def gather_odds(self, slots: NDArray[np.intp]) -> NDArray[np.float64]:
        """Existence log-odds at ``slots``, ``(M, K)``."""
        return self.odds[self._rows(), slots]

    def scatter(
        self,
        slots: NDArray[np.intp],
        mu: NDArray[np.float64],
        Sigma: NDArray[np.float64],
        mask: NDArray[np.bool_] | None = None,
        odds: NDArray[np.float64] | None = None,
    ) -> None:
        """Write landmarks into ``slots`` in place, marking them as existing.

        Parameters
        ----------
        slots : (K,) or (M, K) int; no slot may repeat within one particle.
        mu : (M, K, 2), Sigma : (M, K, 2, 2)
        mask : (M, K) bool or None
            Only entries where ``mask`` is true are written.
        odds : (M, K) float or None
            Existence log-odds to store; ``None`` keeps the slots' values.
        """
        rows = np.broadcast_to(self._rows(), mu.shape[:2])
        cols = np.broadcast_to(slots, mu.shape[:2])
        if mask is not None:
            rows, cols, mu, Sigma = rows[mask], cols[mask], mu[mask], Sigma[mask]
            odds = None if odds is None else np.broadcast_to(odds, mask.shape)[mask]
        self.mu[rows, cols] = mu
        self.Sigma[rows, cols] = Sigma
        self.exists[rows, cols] = True
        if odds is not None:
            self.odds[rows, cols] = odds

    def remove(self, slots: NDArray[np.intp], mask: NDArray[np.bool_]) -> None:
        """Delete the landmarks at ``slots`` where ``mask`` is true (in place)."""
        rows = np.broadcast_to(self._rows(), mask.shape)[mask]
        cols = np.broadcast_to(slots, mask.shape)[mask]
        self.exists[rows, cols] = False
        self.odds[rows, cols] = 0.0

    def take(self, idx: NDArray[np.intp]) -> "DenseMap":
        """The maps of particles ``idx``, copied (``M' = len(idx)``)."""
        return DenseMap(self.mu[idx], self.Sigma[idx], self.exists[idx], self.odds[idx])

    def particle(self, i: int) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
        """Slots, means and covariances of the landmarks in particle ``i``'s map."""
        slots = np.flatnonzero(self.exists[i])
        return slots, self.mu[i, slots].copy(), self.Sigma[i, slots].copy()

    def nbytes(self) -> int:
        """Memory held by the map arrays [bytes]."""
        return self.mu.nbytes + self.Sigma.nbytes + self.exists.nbytes + self.odds.nbytes

    def _rows(self) -> NDArray[np.intp]:
        return np.arange(self.n_particles)[:, None]
