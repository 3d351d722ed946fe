"""Belief update (hand-computed numbers, and the published revision on fresh masses) and the motion model's
constraints and forms."""

import math

import numpy as np
import pytest

from beings_warp.navigation.belief import GridBelief, search_update
from beings_warp.navigation.motion import (
    BlimpModel,
    GroundRobotModel,
    blimp_step_warp,
    wrap_angle,
)


def test_update_by_hand():
    b = GridBelief.uniform([0, 0], [2, 2], 1.0)  # 4 cells of 0.25
    b.update([0.5, 0.5], 0.6)
    # p_i = 0.25 * 0.4 / (1 - 0.25 * 0.6) = 0.1 / 0.85; others 0.25 / 0.85
    np.testing.assert_allclose(b.masses, [[0.1 / 0.85, 0.25 / 0.85], [0.25 / 0.85, 0.25 / 0.85]])
    assert b.masses.sum() == pytest.approx(1.0)
    b.update([1.5, 0.5], 0.5)
    p = 0.25 / 0.85
    norm = 1 - p * 0.5
    np.testing.assert_allclose(b.masses[1, 0], p * 0.5 / norm)
    np.testing.assert_allclose(b.masses[0, 0], (0.1 / 0.85) / norm)


def test_search_update_is_the_papers_revision():
    """p_i <- p_i (1 - q_i) / (1 - p_i q_i), r <- r / (1 - p_i q_i) for every other cell, on fresh masses; the
    input is left as it was, and a certain detection of all the mass changes nothing."""
    rng = np.random.default_rng()
    masses = rng.dirichlet(np.ones(30))
    i, q = int(rng.integers(30)), float(rng.uniform(0.0, 1.0))
    before = masses.copy()
    got = search_update(masses, i, q)
    p = before[i]
    want = np.array([p * (1 - q) / (1 - p * q) if j == i else r / (1 - p * q) for j, r in enumerate(before)])
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert got.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(masses, before)
    one = np.zeros(4)
    one[2] = 1.0
    np.testing.assert_array_equal(search_update(one, 2, 1.0), one)


def test_mass_stays_one_and_q_zero_changes_nothing():
    rng = np.random.default_rng()
    b = GridBelief.uniform([-4.7, -4.7, 0.3], [4.7, 4.7, 1.7], 0.5)
    assert b.shape == (19, 19)
    for _ in range(200):
        b.update(rng.uniform(-5, 5, 3), rng.uniform(0, 1))
        assert b.masses.sum() == pytest.approx(1.0, abs=1e-12)
    before = b.masses.copy()
    b.update([0.0, 0.0], 0.0)
    np.testing.assert_array_equal(b.masses, before)
    with pytest.raises(ValueError, match="q must lie"):
        b.update([0, 0], 1.5)


def test_update_searches_the_border_cell_only_from_within_a_cell_of_the_grid():
    rng = np.random.default_rng()
    b = GridBelief.uniform([0, 0], [2, 2], 1.0)
    b.masses = rng.dirichlet(np.ones(4)).reshape(2, 2)
    before = b.masses.copy()
    for far in ([3.01, 0.5], [0.5, -1.2], [-5.0, 9.0], [np.inf, 0.5]):
        assert not b.covers(far)
        b.update(far, 0.9)  # no cell of the grid searched
        np.testing.assert_array_equal(b.masses, before)
    assert b.covers([2.9, 0.5]) and b.covers([-0.99, 1.5])
    b.update([2.9, 0.5], 0.5)  # just past the edge: the border cell (1, 0)
    p = before[1, 0]
    np.testing.assert_allclose(b.masses[1, 0], p * 0.5 / (1 - p * 0.5))
    np.testing.assert_allclose(b.masses[0, 1], before[0, 1] / (1 - p * 0.5))


def test_mass_lookup_and_entropy():
    b = GridBelief.uniform([0, 0, 0], [3, 3, 3], 1.0, dims=3)
    assert b.entropy() == pytest.approx(math.log(27))
    b.update([0.5, 0.5, 0.5], 1.0)  # certain detection and not found: cell emptied
    assert b.mass_at([[0.5, 0.5, 0.5], [2.5, 2.5, 2.5]]).tolist() == pytest.approx([0.0, 1 / 26])
    assert b.entropy() == pytest.approx(math.log(26))
    assert b.mass_at([[-10.0, 0.5, 0.5]])[0] == 0.0  # clamped to the border cell


def test_motion_step_by_hand():
    m = BlimpModel()
    s = np.array([1.0, 2.0, 1.0, math.pi / 2])
    np.testing.assert_allclose(m.step(s, [0.5, 0, 0, 0]), [1.0, 2.5, 1.0, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(m.step(s, [0, 0.5, 0, 0]), [0.5, 2.0, 1.0, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(m.step(s, [0, 0, -0.3, 0]), [1.0, 2.0, 0.7, math.pi / 2], atol=1e-12)
    out = m.step([0, 0, 0, 3.0], [0, 0, 0, 0.5])
    assert out[3] == pytest.approx(3.5 - 2 * math.pi)


def test_only_one_component_per_step_within_bounds():
    rng = np.random.default_rng()
    m = BlimpModel()
    u = m.sample(rng, (500, 8))
    assert ((u != 0).sum(-1) <= 1).all()
    assert (np.abs(u[..., :3]) <= 0.5).all() and (np.abs(u[..., 3]) <= math.radians(45) + 1e-12).all()
    assert len(np.unique(np.argmax(np.abs(u), -1))) == 4
    raw = rng.normal(size=(100, 4))
    proj = m.project(raw)
    assert ((proj != 0).sum(-1) <= 1).all() and (np.abs(proj[:, :3]) <= 0.5).all()
    g = GroundRobotModel()
    ug = g.sample(rng, (300,))
    assert np.all(ug[:, 1] == 0) and np.all(ug[:, 2] == 0) and (ug[:, 0] != 0).any() and (ug[:, 3] != 0).any()
    assert np.all(g.project(raw)[:, 1:3] == 0)


def test_a_motion_model_owns_its_warp_form():
    """The blimp (and the ground robot, the blimp's F on fewer axes) carry their Warp F; a subclass that replaces
    the NumPy F without giving its Warp form has none (its rollouts stay in NumPy); one that gives it keeps it."""
    from dataclasses import dataclass

    assert BlimpModel().warp_step is blimp_step_warp and GroundRobotModel().warp_step is blimp_step_warp

    @dataclass(frozen=True)
    class Faster(BlimpModel):
        def step(self, states, controls):
            return super().step(states, 2.0 * np.asarray(controls))

    @dataclass(frozen=True)
    class OwnRollout(BlimpModel):
        def rollout(self, state, controls):
            return super().rollout(state, controls)

    @dataclass(frozen=True)
    class Declared(Faster):
        warp_step = blimp_step_warp  # (a stand-in: a real class would give its own F's Warp form)

    assert Faster().warp_step is None and OwnRollout().warp_step is None and Declared().warp_step is blimp_step_warp
    assert Faster.__dataclass_fields__.keys() == BlimpModel.__dataclass_fields__.keys()  # warp_step is no field


def test_motion_model_and_camera_gap_refuse_bad_fields():
    from beings_warp.evaluation.sim import CameraGap

    for make, message in ((lambda: BlimpModel(max_translation=float("nan")), "BlimpModel.max_translation must be a finite number > 0, got nan"),
                          (lambda: GroundRobotModel(max_rotation=0.0), "GroundRobotModel.max_rotation must be a finite number > 0, got 0.0"),
                          (lambda: BlimpModel(axes=()), "motion axes"),
                          (lambda: CameraGap(downscale=0), "CameraGap.downscale must be an integer >= 1, got 0"),
                          (lambda: CameraGap(noise_std=-0.1), "CameraGap.noise_std must be a finite number >= 0, got -0.1")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            make()
    assert CameraGap.realistic().downscale == 2


def test_rollout_matches_repeated_steps():
    rng = np.random.default_rng()
    m = BlimpModel()
    u = m.sample(rng, (16, 5))
    s0 = np.array([0.3, -0.2, 1.0, 0.4])
    states = m.rollout(s0, u)
    for n in range(16):
        s = s0
        for k in range(5):
            s = m.step(s, u[n, k])
            np.testing.assert_allclose(states[n, k], s)
    np.testing.assert_allclose(wrap_angle(np.array([math.pi, -math.pi, 7.0])), [-math.pi, -math.pi, 7.0 - 2 * math.pi])


def _nearest_bin(yaw: float, yaws: int) -> int:
    """The bin whose centre -pi + b 2 pi / yaws lies nearest to yaw on the circle."""
    centres = -np.pi + 2 * np.pi * np.arange(yaws) / yaws
    return int(np.argmin(np.abs(np.angle(np.exp(1j * (yaw - centres))))))


def test_heading_bins_of_random_yaws():
    from beings_warp.navigation.belief import heading_bin

    rng = np.random.default_rng()
    for yaws in (1, 4, 8, int(rng.integers(2, 13))):
        yaw = rng.uniform(-3 * np.pi, 3 * np.pi, 500)  # any number of turns
        np.testing.assert_array_equal(heading_bin(yaw, yaws), [_nearest_bin(y, yaws) for y in yaw])
    assert heading_bin(np.pi - 1e-9, 8) == 0 and heading_bin(-np.pi, 8) == 0 and heading_bin(np.pi / 4, 8) == 5


def test_heading_update_is_the_search_update_of_the_cell_and_bin_observed():
    """An observation at (x, y, yaw) revises the (cell, heading bin) it saw by the published rule, on the flat
    cell * yaws + bin index; the marginal over heading is what `masses` gives; P(s) reads the state's bin."""
    rng = np.random.default_rng()
    yaws = 8
    b = GridBelief.uniform([0.0, 0.0], [3.0, 2.0], 0.5, yaws=yaws)
    assert b.shape == (6, 4) and b.heading_masses.shape == (6, 4, 8) and b.heading_masses.sum() == pytest.approx(1.0)
    joint = rng.dirichlet(np.ones(6 * 4 * yaws)).reshape(6, 4, yaws)
    b.masses = joint
    for _ in range(20):
        pos, yaw, q = rng.uniform([0, 0], [3, 2]), float(rng.uniform(-np.pi, np.pi)), float(rng.uniform(0, 1))
        before = b.heading_masses.copy()
        b.update(pos, q, yaw=yaw)
        i, j = int(pos[0] // 0.5), int(pos[1] // 0.5)
        h = _nearest_bin(yaw, yaws)
        p = before[i, j, h]
        want = before / (1 - p * q)
        want[i, j, h] = p * (1 - q) / (1 - p * q)
        np.testing.assert_allclose(b.heading_masses, want, rtol=1e-12)
        np.testing.assert_allclose(b.masses, b.heading_masses.sum(axis=-1), rtol=1e-15)
        assert b.masses.sum() == pytest.approx(1.0, abs=1e-12)
        assert b.mass_at(pos, yaw) == b.heading_masses[i, j, h] and b.mass_at(pos) == pytest.approx(b.heading_masses[i, j].sum())
    # a mass per cell spreads evenly over its headings; another shape is refused
    cells = rng.dirichlet(np.ones(24)).reshape(6, 4)
    b.masses = cells
    np.testing.assert_allclose(b.heading_masses, np.repeat(cells[..., None] / yaws, yaws, axis=-1), rtol=1e-15)
    np.testing.assert_allclose(b.masses, cells, rtol=1e-12)
    with pytest.raises(ValueError, match=r"GridBelief.masses: expected shape \(6, 4\) or \(6, 4, 8\), got \(4, 6\)"):
        b.masses = cells.T
    with pytest.raises(ValueError, match="GridBelief.yaws must be an integer >= 1"):
        GridBelief.uniform([0.0, 0.0], [3.0, 2.0], 0.5, yaws=0)


def test_one_heading_bin_is_the_belief_over_cells_bit_for_bit():
    """yaws = 1: masses of the grid's shape, every update the published revision of the robot's cell whatever the
    yaw, bit for bit against the revision written out over cells alone."""
    rng = np.random.default_rng()
    b = GridBelief.uniform([-4.7, -4.7, 0.3], [4.7, 4.7, 1.7], 0.5, yaws=1)
    start = rng.dirichlet(np.ones(19 * 19)).reshape(19, 19)
    b.masses = start
    want = start.copy()
    for _ in range(100):
        pos, q = rng.uniform(-4.7, 4.7, 2), float(rng.uniform(0, 1))
        b.update(pos, q, yaw=float(rng.uniform(-np.pi, np.pi)))
        i, j = np.clip(np.floor((pos + 4.7) / (9.4 / 19)).astype(int), 0, 18)
        p = want[i, j]
        norm = 1.0 - p * q
        want = want / norm
        want[i, j] = p * (1.0 - q) / norm
        assert b.masses.shape == (19, 19)
        np.testing.assert_array_equal(b.masses, want)
    np.testing.assert_array_equal(b.heading_masses[..., 0], want)
