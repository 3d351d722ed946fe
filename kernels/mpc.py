"""Warp kernels of the Monte Carlo MPC: occupancy from splats, the rollouts and the rollout cost J.

`splat_occupancy`, dim G: marks every voxel of a grid whose centre lies within
r + 2 sigma_max of an opaque Gaussian's mean (r the robot radius), so a voxel
lookup answers "would the robot, centred here, touch the scene?".

`rollout_states(F)`, dim N: the kernel built around a motion model's Warp F
(beings_warp/motion.py: a model's `warp_step`, e.g. the blimp's kinematics)
that applies F along each control sequence from the robot's state s_0 and
writes the camera-from-world matrix of every predicted pose (the renderer's
view matrices; camera x right, y down, z forward along the yaw, as
beings_warp/camera.py). `state_view_matrices` writes those matrices alone, for
states a model without a Warp F rolled out on the host.

`rollout_costs`, dim N: for rollout n with states s_1..s_K (s_0 the robot),
    C_t = 50 |u_t|_translation + 1000 [collision on s_{t-1} -> s_t or s_t outside the search bounds]
    L_t = C_t / (max(P(s_t), floor) Q(s_t)),   Q = max(q(D(render(s_t))), q_min),  q(D) = 1 - D
    T_t = w_D D(I_t, I_g) + w_P (1 - P(s_t)) + w_G V(s_t)
    J_n = min_{t <= t_c} (sum_{tau <= t} L_tau + T_t)    (J_BEST_PREFIX; J_PAPER: sum_t L_t + T_K, the paper's form)
t_c the rollout's first collision (K where none): the robot stops where its way is blocked, so the states after it
count no more and T at t_c takes V at s_{t_c - 1}, where the robot stands (a step through a thin wall never lands it
behind the wall); the collision count is over every step.
with its parameters in one `RolloutCost` struct (the variant a named field).
P(s) is the belief mass of the cell holding s and, for a belief with heading
bins, of the bin holding s's yaw (`belief_state`), normalised by the largest
mass (so L keeps the units of C; the ranking is the paper's). The w_P term
(ours, not the paper's) makes ending a rollout in an already searched cell
cost more. V is the belief's cost-to-go (expected free-space distance to the
goal, beings_warp/navigation/cost_to_go.py), bilinear between the centres of its path cells.
J_BEST_PREFIX (ours) scores a sequence by its best stopping point: the robot
replans every step, so a rollout that passes the goal's view at t < K is as
good as its first t steps, not penalised for turning away afterwards.
q(D) is `q_from_dissimilarity` (its NumPy twin `q_from_dissimilarity_np`
gives the belief's update the same q).
"""

import functools

import numpy as np
import warp as wp


@wp.kernel
def splat_occupancy(
    means: wp.array(dtype=wp.vec3),
    scales: wp.array(dtype=wp.vec3),
    opacities: wp.array(dtype=float),
    min_opacity: float,
    radius: float,
    origin: wp.vec3,
    voxel: float,
    nx: int,
    ny: int,
    nz: int,
    occupied: wp.array3d(dtype=wp.uint8),
):
    g = wp.tid()
    if opacities[g] < min_opacity:
        return
    mu = means[g]
    s = scales[g]
    reach = radius + 2.0 * wp.max(s[0], wp.max(s[1], s[2]))
    i0 = wp.max(int(wp.floor((mu[0] - reach - origin[0]) / voxel)), 0)
    i1 = wp.min(int(wp.floor((mu[0] + reach - origin[0]) / voxel)), nx - 1)
    j0 = wp.max(int(wp.floor((mu[1] - reach - origin[1]) / voxel)), 0)
    j1 = wp.min(int(wp.floor((mu[1] + reach - origin[1]) / voxel)), ny - 1)
    k0 = wp.max(int(wp.floor((mu[2] - reach - origin[2]) / voxel)), 0)
    k1 = wp.min(int(wp.floor((mu[2] + reach - origin[2]) / voxel)), nz - 1)
    r2 = reach * reach
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            for k in range(k0, k1 + 1):
                c = origin + wp.vec3((float(i) + 0.5) * voxel, (float(j) + 0.5) * voxel, (float(k) + 0.5) * voxel)
                if wp.length_sq(c - mu) <= r2:
                    occupied[i, j, k] = wp.uint8(1)


@wp.func
def is_occupied(p: wp.vec3, occupied: wp.array3d(dtype=wp.uint8), origin: wp.vec3, voxel: float) -> int:
    """1 where p's voxel is occupied or p lies outside the grid."""
    i = int(wp.floor((p[0] - origin[0]) / voxel))
    j = int(wp.floor((p[1] - origin[1]) / voxel))
    k = int(wp.floor((p[2] - origin[2]) / voxel))
    if i < 0 or j < 0 or k < 0 or i >= occupied.shape[0] or j >= occupied.shape[1] or k >= occupied.shape[2]:
        return 1
    return int(occupied[i, j, k])


@wp.func
def belief_cell(p: wp.vec3, lo: wp.vec3, cell: wp.vec3, nx: int, ny: int, nz: int) -> int:
    """Flat index of the belief cell holding p (clamped to the grid; nz 1 for an x-y belief)."""
    i = wp.clamp(int(wp.floor((p[0] - lo[0]) / cell[0])), 0, nx - 1)
    j = wp.clamp(int(wp.floor((p[1] - lo[1]) / cell[1])), 0, ny - 1)
    k = int(0)
    if nz > 1:
        k = wp.clamp(int(wp.floor((p[2] - lo[2]) / cell[2])), 0, nz - 1)
    return (i * ny + j) * nz + k


@wp.func
def heading_bin(yaw: float, yaws: int) -> int:
    """belief.heading_bin: bin b centred on -pi + b 2 pi / yaws, b = floor((yaw + pi) / w + 1/2) mod yaws."""
    w = 2.0 * wp.pi / float(yaws)
    b = int(wp.floor((yaw + wp.pi) / w + 0.5))
    return ((b % yaws) + yaws) % yaws


@wp.func
def belief_state(s: wp.vec4, lo: wp.vec3, cell: wp.vec3, nx: int, ny: int, nz: int, yaws: int) -> int:
    """Flat (cell, heading bin) index of state s = (x, y, z, yaw): cell * yaws + bin (GridBelief.state_index)."""
    return belief_cell(wp.vec3(s[0], s[1], s[2]), lo, cell, nx, ny, nz) * yaws + heading_bin(s[3], yaws)


@wp.func
def bilinear_cell_values(p: wp.vec3, values: wp.array2d(dtype=float), lo: wp.vec3, cell: wp.vec3) -> float:
    """values (nx, ny) given at x-y cell centres, interpolated at p; clamped to the grid."""
    nx = values.shape[0]
    ny = values.shape[1]
    fx = wp.clamp((p[0] - lo[0]) / cell[0] - 0.5, 0.0, float(nx - 1))
    fy = wp.clamp((p[1] - lo[1]) / cell[1] - 0.5, 0.0, float(ny - 1))
    i0 = wp.clamp(int(wp.floor(fx)), 0, wp.max(nx - 2, 0))
    j0 = wp.clamp(int(wp.floor(fy)), 0, wp.max(ny - 2, 0))
    i1 = wp.min(i0 + 1, nx - 1)
    j1 = wp.min(j0 + 1, ny - 1)
    tx = fx - float(i0)
    ty = fy - float(j0)
    a = values[i0, j0] * (1.0 - ty) + values[i0, j1] * ty
    b = values[i1, j0] * (1.0 - ty) + values[i1, j1] * ty
    return a * (1.0 - tx) + b * tx


@wp.func
def pose_view_matrix(s: wp.vec4) -> wp.mat44:
    """Camera-from-world [R^T | -R^T p] of pose (x, y, z, yaw), R's columns the camera axes in the world:
    x = (sin yaw, -cos yaw, 0), y = (0, 0, -1), z = (cos yaw, sin yaw, 0)."""
    c = wp.cos(s[3])
    sn = wp.sin(s[3])
    return wp.mat44(
        sn, -c, 0.0, -(sn * s[0] - c * s[1]),
        0.0, 0.0, -1.0, s[2],
        c, sn, 0.0, -(c * s[0] + sn * s[1]),
        0.0, 0.0, 0.0, 1.0,
    )  # fmt: skip


@wp.func
def q_from_dissimilarity(dissimilarity: float) -> float:
    """The paper's Q(s) = 1 - D(I_g, H(s)) = q_i: the success rate of finding the goal from a view whose
    dissimilarity to the goal image is D (`q_from_dissimilarity_np` is its NumPy twin)."""
    return 1.0 - dissimilarity


def q_from_dissimilarity_np(dissimilarity: float | np.ndarray) -> float | np.ndarray:
    """`q_from_dissimilarity` on the host (the belief's update): q = 1 - D, for a number or an array."""
    return 1.0 - dissimilarity


@functools.cache
def rollout_states(step: wp.Function) -> wp.Kernel:
    """The rollout kernel of a motion model's Warp F, `step(s: wp.vec4, u: wp.vec4) -> wp.vec4` (e.g.
    beings_warp/motion.py `blimp_step_warp`), built once per F. dim N: inputs start (1,) vec4 = s_0 and
    controls (N, K) vec4; outputs states[n, t] = s_{t+1} = F(s_t, u_t) and viewmats[n K + t] =
    pose_view_matrix(s_{t+1})."""

    def kernel(
        start: wp.array(dtype=wp.vec4),
        controls: wp.array2d(dtype=wp.vec4),
        states: wp.array2d(dtype=wp.vec4),
        viewmats: wp.array(dtype=wp.mat44),
    ):
        n = wp.tid()
        horizon = controls.shape[1]
        s = start[0]
        for t in range(horizon):
            s = step(s, controls[n, t])
            states[n, t] = s
            viewmats[n * horizon + t] = pose_view_matrix(s)

    kernel.__name__ = kernel.__qualname__ = f"rollout_states_{step.key}"
    return wp.kernel(kernel, module="unique")


@wp.kernel
def state_view_matrices(states: wp.array2d(dtype=wp.vec4), viewmats: wp.array(dtype=wp.mat44)):
    """dim N: viewmats[n K + t] = pose_view_matrix(states[n, t]), for states rolled out on the host (a motion
    model without a Warp F)."""
    n = wp.tid()
    horizon = states.shape[1]
    for t in range(horizon):
        viewmats[n * horizon + t] = pose_view_matrix(states[n, t])


J_PAPER = wp.constant(0)  # RolloutCost.variant: J = sum_t L_t + T_K, the terminal terms at s_K (the paper's form)
J_BEST_PREFIX = wp.constant(1)  # RolloutCost.variant: J = min_t (sum_{tau <= t} L_tau + T_t) (ours)


@wp.struct
class RolloutCost:
    """The parameters of J (`rollout_costs`): the belief's grid, the search box, the occupancy grid's frame,
    the weights of C, L and T, and which J (`variant`: J_PAPER or J_BEST_PREFIX)."""

    belief_lo: wp.vec3  # the belief grid's lower corner (z 0 for an x-y belief)
    belief_cell: wp.vec3  # its cell sizes (z 1 for an x-y belief)
    belief_nx: int  # its cells per axis (nz 1 for an x-y belief)
    belief_ny: int
    belief_nz: int
    belief_yaws: int  # its heading bins (1: none)
    to_go_cell: wp.vec3  # V's path cells (the belief's cells cut s x s; the same lower corner)
    search_lo: wp.vec3  # states outside [search_lo, search_hi] count as collisions
    search_hi: wp.vec3
    occupancy_origin: wp.vec3  # corner of the occupancy grid's voxel (0, 0, 0)
    voxel: float  # its voxel size
    move_cost: float  # C per metre moved
    collision_cost: float  # C per collision
    terminal_weight: float  # w_D
    belief_weight: float  # w_P
    belief_floor: float  # floor on P / max P in L
    goal_weight: float  # w_G
    q_min: float  # floor on Q in L
    collision_checks: int  # occupancy lookups per predicted step
    variant: int  # J_PAPER or J_BEST_PREFIX


@wp.kernel
def rollout_costs(
    step: wp.array(dtype=float),
    states: wp.array2d(dtype=wp.vec4),
    controls: wp.array2d(dtype=wp.vec4),
    dissim: wp.array(dtype=float),
    belief: wp.array(dtype=float),
    occupied: wp.array3d(dtype=wp.uint8),
    cost_to_go: wp.array2d(dtype=float),
    cost: RolloutCost,
    costs: wp.array(dtype=float),
    collisions: wp.array(dtype=int),
):
    """J of rollout n (the module's formula, with `cost`'s parameters) and its collision count; step = (robot x,
    y, z, largest belief mass), in device memory so that a captured CUDA graph of the MPC step reads each step's
    values; dissim[n K + t] = D of the view at s_{t+1}; belief the masses in flat (cell, heading bin) order
    (GridBelief.heading_masses)."""
    n = wp.tid()
    horizon = states.shape[1]
    total = float(0.0)
    best = float(0.0)
    hits = int(0)
    prev = wp.vec3(step[0], step[1], step[2])
    belief_max = step[3]
    checks = cost.collision_checks
    stopped = int(0)
    for t in range(horizon):
        s = states[n, t]
        p = wp.vec3(s[0], s[1], s[2])
        u = controls[n, t]
        c = cost.move_cost * wp.length(wp.vec3(u[0], u[1], u[2]))
        hit = int(0)
        for m in range(1, checks + 1):
            q = prev + (p - prev) * (float(m) / float(checks))
            if is_occupied(q, occupied, cost.occupancy_origin, cost.voxel) == 1:
                hit = 1
        lo = cost.search_lo
        hi = cost.search_hi
        if p[0] < lo[0] or p[1] < lo[1] or p[2] < lo[2]:
            hit = 1
        if p[0] > hi[0] or p[1] > hi[1] or p[2] > hi[2]:
            hit = 1
        hits += hit
        if stopped == 0:
            c = c + cost.collision_cost * float(hit)
            cell = belief_state(s, cost.belief_lo, cost.belief_cell, cost.belief_nx, cost.belief_ny, cost.belief_nz, cost.belief_yaws)
            mass = belief[cell] / belief_max
            d = dissim[n * horizon + t]
            quality = wp.max(q_from_dissimilarity(d), cost.q_min)
            total += c / (wp.max(mass, cost.belief_floor) * quality)
            to_go = float(0.0)
            if cost.goal_weight != 0.0:
                at = p
                if hit == 1:  # the robot stops where the way is blocked: V where it stands, not behind the wall
                    at = prev
                to_go = cost.goal_weight * bilinear_cell_values(at, cost_to_go, cost.belief_lo, cost.to_go_cell)
            here = total + cost.terminal_weight * d + cost.belief_weight * (1.0 - mass) + to_go
            if t == 0 or (cost.variant == J_BEST_PREFIX and here < best) or (cost.variant == J_PAPER and t == horizon - 1):
                best = here
            if hit == 1 and cost.variant == J_BEST_PREFIX:
                stopped = 1  # its later states are never reached
        prev = p
    costs[n] = best
    collisions[n] = hits
