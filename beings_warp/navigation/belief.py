"""The belief pi over where the goal image was taken: a grid over the search space.

Process-aware Bayesian search theory (BEINGS, Sec. IV-A). Cells S_1..S_M with
masses p_1..p_M summing to 1, uniform at first. Searching cell i with
detection probability q_i (here q = 1 - D, the similarity of the current view
to the goal) and not finding the goal revises

    p_i <- p_i (1 - q_i) / (1 - p_i q_i),     p_r <- p_r / (1 - p_i q_i)  for r != i,

so the masses still sum to 1; q_i = 0 changes nothing (`search_update`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from beings_warp.checks import check_box


def search_update(masses: np.ndarray, cell: int, q: float) -> np.ndarray:
    """The belief after an unsuccessful search of `cell` with detection probability q (DESIGN.md step 2; the
    paper's Eqs. revise and update): masses (M,) in flat cell order, p = masses[cell],

        p <- p (1 - q) / (1 - p q),     r <- r / (1 - p q)  for every other cell's r.

    The masses where 1 - p q <= 0 (all mass in the cell and a certain detection: nothing left to learn)."""
    p = masses[cell]
    norm = 1.0 - p * q
    if norm <= 0.0:
        return masses
    out = masses.copy()  # (in place on a copy: the masses keep their dtype)
    out /= norm
    out[cell] = p * (1.0 - q) / norm
    return out


@dataclass
class GridBelief:
    """Masses over a regular grid of cells (2-D over x, y by default, or 3-D with z)."""

    lo: np.ndarray  # (D,) lower corner of the search space
    hi: np.ndarray  # (D,) upper corner
    shape: tuple[int, ...]  # cells per axis
    masses: np.ndarray  # shape, sums to 1

    @classmethod
    def uniform(cls, lo, hi, cell: float, dims: int = 2) -> "GridBelief":
        """Uniform prior over [lo, hi] (first `dims` axes: 2 for x, y; 3 adds z) with cells of about `cell` metres."""
        if dims not in (2, 3):
            raise ValueError(f"belief dims must be 2 (x, y) or 3 (x, y, z), got {dims}")
        if not (np.isfinite(cell) and cell > 0):
            raise ValueError(f"belief cell size must be > 0, got {cell}")
        lo, hi = check_box("belief bounds", np.ravel(lo)[:dims], np.ravel(hi)[:dims], names=("lo", "hi"), size=dims)
        shape = tuple(int(n) for n in np.maximum(1, np.round((hi - lo) / cell)))
        masses = np.full(shape, 1.0 / np.prod(shape))
        return cls(lo, hi, shape, masses)

    @property
    def dims(self) -> int:
        return len(self.shape)

    @property
    def cell_size(self) -> np.ndarray:
        return (self.hi - self.lo) / np.array(self.shape)

    def cell_index(self, positions) -> np.ndarray:
        """Flat cell index of each position (..., >= dims); positions outside are clamped to the border cells."""
        p = np.asarray(positions, dtype=np.float64)[..., : self.dims]
        ijk = np.floor((p - self.lo) / self.cell_size).astype(np.int64)
        ijk = np.clip(ijk, 0, np.array(self.shape) - 1)
        return np.ravel_multi_index(tuple(np.moveaxis(ijk, -1, 0)), self.shape)

    def cell_centres(self) -> np.ndarray:
        """(M, dims) centres in flat-index order."""
        axes = [self.lo[d] + (np.arange(n) + 0.5) * self.cell_size[d] for d, n in enumerate(self.shape)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, self.dims)

    def mass_at(self, positions) -> np.ndarray:
        """P(s): the mass of the cell holding each position."""
        return self.masses.reshape(-1)[self.cell_index(positions)]

    def covers(self, position) -> bool:
        """Whether `position` lies within one cell of the grid (a robot against a wall, just past the search box's
        edge, still searches the border cell; one farther out searches none of the cells)."""
        p = np.asarray(position, dtype=np.float64)[..., : self.dims]
        return bool(np.all((p >= self.lo - self.cell_size) & (p <= self.hi + self.cell_size)))

    def update(self, position, q: float) -> None:
        """An unsuccessful search of the cell at `position` with detection probability q in [0, 1]; nothing where
        the position is farther than a cell outside the grid (`covers`): no cell was searched."""
        if not 0.0 <= q <= 1.0 or not np.isfinite(q):
            raise ValueError(f"detection probability q must lie in [0, 1], got {q}")
        if not self.covers(position):
            return
        i = int(self.cell_index(np.asarray(position))[()])
        self.masses = search_update(self.masses.reshape(-1), i, q).reshape(self.shape)

    def entropy(self) -> float:
        """Shannon entropy (nats) of the belief."""
        m = self.masses[self.masses > 0]
        return float(-(m * np.log(m)).sum())

    def argmax_position(self) -> np.ndarray:
        """Centre of the most probable cell."""
        return self.cell_centres()[int(np.argmax(self.masses))]
