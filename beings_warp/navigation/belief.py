"""The belief pi over where the goal image was taken: a grid over the search space.

Process-aware Bayesian search theory (BEINGS, Sec. IV-A). Cells S_1..S_M with
masses p_1..p_M summing to 1, uniform at first. Here a cell may be a pair
(x-y cell, heading bin) (ours, `GridBelief(yaws=...)`): the view the robot
observed searches the cell it stands in looking the way it looks, not every
heading there. Searching cell i with detection probability q_i (here q = 1 - D,
the similarity of the current view to the goal) and not finding the goal revises

    p_i <- p_i (1 - q_i) / (1 - p_i q_i),     p_r <- p_r / (1 - p_i q_i)  for r != i,

so the masses still sum to 1; q_i = 0 changes nothing (`search_update`).
"""

from __future__ import annotations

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


def heading_bin(yaw, yaws: int) -> np.ndarray:
    """The heading bin (0..yaws-1) of each yaw (radians): bin b is centred on -pi + b w, w = 2 pi / yaws (the
    similarity prior's headings, priors.cell_heading_poses), b = floor((yaw + pi) / w + 1/2) mod yaws."""
    w = 2.0 * np.pi / yaws
    return np.mod(np.floor((np.asarray(yaw, dtype=np.float64) + np.pi) / w + 0.5).astype(np.int64), yaws)


class GridBelief:
    """Masses over a regular grid of cells (2-D over x, y by default, or 3-D with z), optionally split over `yaws`
    heading bins (`heading_bin`): the mass of (cell, bin) is the probability that the goal image was taken in the
    cell looking into the bin.

    `heading_masses` holds them, shape `shape` + (yaws,), summing to 1; `masses` is their marginal over heading,
    shape `shape` (what V, the priors and the viewers read). Setting `masses` to an array of shape `shape` spreads
    each cell's mass evenly over its headings; one of shape `shape` + (yaws,) sets the heading masses. With yaws = 1
    `masses` is the one array (no sum), as before the heading axis existed."""

    def __init__(self, lo, hi, shape: tuple[int, ...], masses, yaws: int = 1) -> None:
        if isinstance(yaws, bool) or not isinstance(yaws, (int, np.integer)) or yaws < 1:
            raise ValueError(f"GridBelief.yaws must be an integer >= 1 (heading bins), got {yaws!r}")
        self.lo = np.asarray(lo, dtype=np.float64)
        self.hi = np.asarray(hi, dtype=np.float64)
        self.shape = tuple(int(n) for n in shape)
        self.yaws = int(yaws)
        self.masses = masses

    @classmethod
    def uniform(cls, lo, hi, cell: float, dims: int = 2, yaws: int = 1) -> GridBelief:
        """Uniform prior over [lo, hi] (first `dims` axes: 2 for x, y; 3 adds z) with cells of about `cell` metres,
        and `yaws` heading bins (1: no heading axis)."""
        if dims not in (2, 3):
            raise ValueError(f"belief dims must be 2 (x, y) or 3 (x, y, z), got {dims}")
        if not (np.isfinite(cell) and cell > 0):
            raise ValueError(f"belief cell size must be > 0, got {cell}")
        lo, hi = check_box("belief bounds", np.ravel(lo)[:dims], np.ravel(hi)[:dims], names=("lo", "hi"), size=dims)
        shape = tuple(int(n) for n in np.maximum(1, np.round((hi - lo) / cell)))
        masses = np.full(shape, 1.0 / np.prod(shape))
        return cls(lo, hi, shape, masses, yaws)

    @property
    def masses(self) -> np.ndarray:
        """The masses per cell (shape `shape`): the heading masses summed over heading."""
        return self._heading[..., 0] if self.yaws == 1 else self._heading.sum(axis=-1)

    @masses.setter
    def masses(self, values) -> None:
        v = np.asarray(values)
        if v.shape == self.shape:
            self._heading = v[..., None] if self.yaws == 1 else np.repeat(v[..., None] / self.yaws, self.yaws, axis=-1)
        elif v.shape == self.shape + (self.yaws,):
            self._heading = v
        else:
            raise ValueError(f"GridBelief.masses: expected shape {self.shape} or {self.shape + (self.yaws,)}, got {v.shape}")

    @property
    def heading_masses(self) -> np.ndarray:
        """The masses per (cell, heading bin), shape `shape` + (yaws,), summing to 1."""
        return self._heading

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

    def state_index(self, positions, yaw) -> np.ndarray:
        """Flat (cell, heading bin) index, cell * yaws + bin, of each position (..., >= dims) and yaw (...): the
        index into heading_masses.reshape(-1)."""
        return self.cell_index(positions) * self.yaws + heading_bin(yaw, self.yaws)

    def cell_centres(self) -> np.ndarray:
        """(M, dims) centres in flat-index order."""
        axes = [self.lo[d] + (np.arange(n) + 0.5) * self.cell_size[d] for d, n in enumerate(self.shape)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, self.dims)

    def mass_at(self, positions, yaw=None) -> np.ndarray:
        """P(s): the mass of the cell holding each position; with `yaw`, of its (cell, heading bin)."""
        if yaw is None:
            return self.masses.reshape(-1)[self.cell_index(positions)]
        return self._heading.reshape(-1)[self.state_index(positions, yaw)]

    def covers(self, position) -> bool:
        """Whether `position` lies within one cell of the grid (a robot against a wall, just past the search box's
        edge, still searches the border cell; one farther out searches none of the cells)."""
        p = np.asarray(position, dtype=np.float64)[..., : self.dims]
        return bool(np.all((p >= self.lo - self.cell_size) & (p <= self.hi + self.cell_size)))

    def update(self, position, q: float, yaw: float = 0.0) -> None:
        """An unsuccessful search with detection probability q in [0, 1] of the cell at `position` looking along
        `yaw` (its heading bin; with yaws = 1 the cell): `search_update` on the flat (cell, bin) index. Nothing
        where the position is farther than a cell outside the grid (`covers`): no cell was searched."""
        if not 0.0 <= q <= 1.0 or not np.isfinite(q):
            raise ValueError(f"detection probability q must lie in [0, 1], got {q}")
        if not np.isfinite(yaw):
            raise ValueError(f"GridBelief.update: yaw must be a finite number of radians, got {yaw}")
        if not self.covers(position):
            return
        i = int(self.state_index(np.asarray(position), yaw)[()])
        self._heading = search_update(self._heading.reshape(-1), i, q).reshape(self._heading.shape)

    def entropy(self) -> float:
        """Shannon entropy (nats) of the belief over (cell, heading bin)."""
        m = self._heading[self._heading > 0]
        return float(-(m * np.log(m)).sum())

    def argmax_position(self) -> np.ndarray:
        """Centre of the most probable cell (masses over heading summed)."""
        return self.cell_centres()[int(np.argmax(self.masses))]
