"""Warp kernel of the occupancy's free-space carving (beings_warp/scene/occupancy.py).

`carve_rays`, dim (C, M): the ray from capture camera c's centre a_c toward
target point t_m (an obstacle splat's mean) is walked voxel by voxel (3-D DDA,
Amanatides and Woo: every voxel the segment a_c -> t_m crosses, in order) and
each voxel it crosses is marked seen-free, until the first voxel a splat core
marks (the surface the ray hits; that voxel and those behind it are not
marked), the target's voxel or the grid's edge. With a forward axis f_c (a
posed camera), a target behind the camera (f_c . (t_m - a_c) <= 0) casts no
ray; f_c = 0 casts every one.
"""

import warp as wp

BIG = 1.0e30


@wp.func
def axis_crossing(q: float, u: float, i: int) -> wp.vec2:
    """(t of the first voxel boundary crossed along an axis, t between boundaries) for a ray at q (voxel units)
    moving at u per unit t, in voxel i; both BIG where u = 0."""
    if u > 0.0:
        return wp.vec2((float(i) + 1.0 - q) / u, 1.0 / u)
    if u < 0.0:
        return wp.vec2((float(i) - q) / u, -1.0 / u)
    return wp.vec2(BIG, BIG)


@wp.kernel
def carve_rays(
    centres: wp.array(dtype=wp.vec3),
    forwards: wp.array(dtype=wp.vec3),
    targets: wp.array(dtype=wp.vec3),
    cores: wp.array3d(dtype=wp.uint8),
    origin: wp.vec3,
    voxel: float,
    carved: wp.array3d(dtype=wp.uint8),
):
    c, m = wp.tid()
    a = centres[c]
    d = targets[m] - a
    length = wp.length(d)
    if length <= 1.0e-9:
        return
    f = forwards[c]
    if wp.length_sq(f) > 0.0 and wp.dot(f, d) <= 0.0:
        return
    nx = cores.shape[0]
    ny = cores.shape[1]
    nz = cores.shape[2]
    u = d / length
    q = (a - origin) / voxel  # the ray in voxel units: q + t u, t in [0, length / voxel]
    t_end = length / voxel
    i = int(wp.floor(q[0]))
    j = int(wp.floor(q[1]))
    k = int(wp.floor(q[2]))
    cx = axis_crossing(q[0], u[0], i)
    cy = axis_crossing(q[1], u[1], j)
    cz = axis_crossing(q[2], u[2], k)
    tx = cx[0]
    ty = cy[0]
    tz = cz[0]
    si = 1
    if u[0] < 0.0:
        si = -1
    sj = 1
    if u[1] < 0.0:
        sj = -1
    sk = 1
    if u[2] < 0.0:
        sk = -1
    for _step in range(nx + ny + nz + 3):
        if i < 0 or j < 0 or k < 0 or i >= nx or j >= ny or k >= nz:
            return
        if cores[i, j, k] != wp.uint8(0):
            return
        carved[i, j, k] = wp.uint8(1)
        t = wp.min(tx, wp.min(ty, tz))
        if t > t_end:
            return
        if t == tx:
            i += si
            tx += cx[1]
        elif t == ty:
            j += sj
            ty += cy[1]
        else:
            k += sk
            tz += cz[1]
