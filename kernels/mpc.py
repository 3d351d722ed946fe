"""Warp kernels of the Monte Carlo MPC: occupancy from splats and the rollout cost J.

`splat_occupancy`, dim G: marks every voxel of a grid whose centre lies within
r + 2 sigma_max of an opaque Gaussian's mean (r the robot radius), so a voxel
lookup answers "would the robot, centred here, touch the scene?".

`rollout_states`, dim N: the motion model F (beings_warp/motion.py, the blimp's kinematics) applied
along each control sequence from the robot's state s_0,
    x' = x + cos(yaw) vx - sin(yaw) vy,  y' = y + sin(yaw) vx + cos(yaw) vy,  z' = z + vz,
    yaw' = wrap(yaw + omega),
and the camera-from-world matrix of every predicted pose (the renderer's view matrices; camera x right,
y down, z forward along the yaw, as beings_warp/camera.py).

`rollout_costs`, dim N: for rollout n with states s_1..s_K (s_0 the robot),
    C_t = 50 |u_t|_translation + 1000 [collision on s_{t-1} -> s_t or s_t outside the search bounds]
    L_t = C_t / (max(P(s_t), floor) Q(s_t)),   Q = max(1 - D(render(s_t)), q_min)
    T_t = w_D D(I_t, I_g) + w_P (1 - P(s_t)) + w_G V(s_t)
    J_n = min_t (sum_{tau <= t} L_tau + T_t)    (best_prefix; else sum_t L_t + T_K, the paper's form)
where P(s) is the belief mass of the cell holding s, normalised by the
largest mass (so L keeps the units of C; the ranking is the paper's). The
w_P term (ours, not the paper's) makes ending a rollout in an already searched
cell cost more. V is the belief's cost-to-go (expected free-space distance to
the goal, beings_warp/cost_to_go.py), bilinear between x-y cell centres.
best_prefix (ours) scores a sequence by its best stopping point: the robot
replans every step, so a rollout that passes the goal's view at t < K is as
good as its first t steps, not penalised for turning away afterwards.
"""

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
    i = wp.clamp(int(wp.floor((p[0] - lo[0]) / cell[0])), 0, nx - 1)
    j = wp.clamp(int(wp.floor((p[1] - lo[1]) / cell[1])), 0, ny - 1)
    k = int(0)
    if nz > 1:
        k = wp.clamp(int(wp.floor((p[2] - lo[2]) / cell[2])), 0, nz - 1)
    return (i * ny + j) * nz + k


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
def wrap_angle(a: float) -> float:
    """a into [-pi, pi)."""
    return a - 2.0 * wp.pi * wp.floor((a + wp.pi) / (2.0 * wp.pi))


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


@wp.kernel
def rollout_states(
    start: wp.array(dtype=wp.vec4),
    controls: wp.array2d(dtype=wp.vec4),
    integrate: int,
    states: wp.array2d(dtype=wp.vec4),
    viewmats: wp.array(dtype=wp.mat44),
):
    """States s_1..s_K of sequence n from s_0 = start[0] under F (integrate = 1; 0: states are given, as
    from a motion model of the caller's), and their view matrices viewmats[n K + t]."""
    n = wp.tid()
    horizon = controls.shape[1]
    s = start[0]
    for t in range(horizon):
        if integrate != 0:
            u = controls[n, t]
            c = wp.cos(s[3])
            sn = wp.sin(s[3])
            s = wp.vec4(s[0] + c * u[0] - sn * u[1], s[1] + sn * u[0] + c * u[1], s[2] + u[2], wrap_angle(s[3] + u[3]))
            states[n, t] = s
        else:
            s = states[n, t]
        viewmats[n * horizon + t] = pose_view_matrix(s)


@wp.kernel
def rollout_costs(
    step: wp.array(dtype=float),
    states: wp.array2d(dtype=wp.vec4),
    controls: wp.array2d(dtype=wp.vec4),
    dissim: wp.array(dtype=float),
    belief: wp.array(dtype=float),
    belief_lo: wp.vec3,
    belief_cell_size: wp.vec3,
    belief_nx: int,
    belief_ny: int,
    belief_nz: int,
    search_lo: wp.vec3,
    search_hi: wp.vec3,
    occupied: wp.array3d(dtype=wp.uint8),
    occ_origin: wp.vec3,
    voxel: float,
    move_cost: float,
    collision_cost: float,
    terminal_weight: float,
    belief_weight: float,
    belief_floor: float,
    cost_to_go: wp.array2d(dtype=float),
    goal_weight: float,
    best_prefix: int,
    q_min: float,
    checks_per_step: int,
    costs: wp.array(dtype=float),
    collisions: wp.array(dtype=int),
):
    """J of rollout n; step = (robot x, y, z, largest belief mass), in device memory so that a captured
    CUDA graph of the MPC step reads each step's values."""
    n = wp.tid()
    horizon = states.shape[1]
    total = float(0.0)
    best = float(0.0)
    hits = int(0)
    prev = wp.vec3(step[0], step[1], step[2])
    belief_max = step[3]
    for t in range(horizon):
        s = states[n, t]
        p = wp.vec3(s[0], s[1], s[2])
        u = controls[n, t]
        c = move_cost * wp.length(wp.vec3(u[0], u[1], u[2]))
        hit = int(0)
        for m in range(1, checks_per_step + 1):
            q = prev + (p - prev) * (float(m) / float(checks_per_step))
            if is_occupied(q, occupied, occ_origin, voxel) == 1:
                hit = 1
        if p[0] < search_lo[0] or p[1] < search_lo[1] or p[2] < search_lo[2]:
            hit = 1
        if p[0] > search_hi[0] or p[1] > search_hi[1] or p[2] > search_hi[2]:
            hit = 1
        c = c + collision_cost * float(hit)
        hits += hit
        mass = belief[belief_cell(p, belief_lo, belief_cell_size, belief_nx, belief_ny, belief_nz)] / belief_max
        d = dissim[n * horizon + t]
        quality = wp.max(1.0 - d, q_min)
        total += c / (wp.max(mass, belief_floor) * quality)
        to_go = float(0.0)
        if goal_weight != 0.0:
            to_go = goal_weight * bilinear_cell_values(p, cost_to_go, belief_lo, belief_cell_size)
        here = total + terminal_weight * d + belief_weight * (1.0 - mass) + to_go
        if t == 0 or (best_prefix != 0 and here < best) or (best_prefix == 0 and t == horizon - 1):
            best = here
        prev = p
    costs[n] = best
    collisions[n] = hits
