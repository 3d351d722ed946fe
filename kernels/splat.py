"""Warp kernels of the tile-based 3DGS rasteriser, batched over views.

The pipeline for V views of G Gaussians (each kernel a pure function of its
arrays; the device is the caller's choice):

1. `chunk_visibility`, dim (V, C), and `compact_drawn`: the (view, chunk) pairs that may draw anything, packed
   in order; `count_splats` over them: EWA splatting. For camera-space mean
   t = W mu + w and Jacobian J of the pinhole at t (t_x/t_z, t_y/t_z clamped to
   1.3x the frustum as in the Inria code),
       Sigma' = J W Sigma W^T J^T + 0.3 I,   conic = Sigma'^-1,
       mu' = (f_x t_x / t_z + c_x, f_y t_y / t_z + c_y).
   A Gaussian is kept where t_z > near and its support (below) overlaps the
   image; each drawn (view, chunk) pair writes (kept, tiles touched) and a mask of
   its kept members.
2. An inclusive scan of those counts gives every kept pair its record slot and
   its run of sort keys; `write_splats`, over the same packed pairs, projects the
   kept members again and writes the record (with the
   SH colour) and one key per tile (16x16 by default) touched, key = (view * tiles + tile)
   << 32 | depth_q, depth_q = ln(t_z / near) / ln(far / near) * 4e9 (`depth_key`). No
   atomics: the order, and so the image, is the same on every device and every run.
   On CPUs `bin_splats_serial` does steps 1 and 2 in one pass on one thread (a CPU
   launch runs on one thread anyway), projecting each Gaussian once, into the same slots.
3. Warp's radix sort over the keys, then `tile_ranges` finds each tile's run. The
   sort reads the tile number and the top 32 - b bits of depth_q, b the bits of the
   tile numbers of the whole render call (at most 32 - DEPTH_KEY_BITS = 16; the same for
   every pass a call is split into, so a view renders the same on any number of CPU
   threads): four 8-bit passes instead of six for 512 views of 48 tiles, ties broken by
   record order; the log key keeps the depth step relative (at 16 bits 2^16 ln(far /
   near) / DEPTH_KEY_MAX: 1.4e-4 t_z at near 0.2, far 1000). Keys are uint32,
   tile << D | depth_q >> (32 - D) with D = 32 - b, where the call's tiles fit 16 bits, and
   int64 (D = 32) past that: the same bits sorted either way (`sort_key`).
4. Front-to-back alpha blending of each pixel over its tile's run,
       sigma = 1/2 d^T conic d,  alpha = min(0.99, o exp(-sigma)),
       C = sum_i c_i alpha_i T_i,  T_{i+1} = T_i (1 - alpha_i),
   skipping alpha < 1/255 and stopping before T would fall below 1e-4:
   `composite_pixels` (one thread per pixel, a tile's pixels consecutive),
   `composite_shared(batch)` (the same, the run read in batches gathered into
   shared memory by the tile's block), `composite_tiles` (one thread per tile,
   splat-major, for CPUs). Records are columns of a (REC_FIELDS, R) array; a gathering shared compositor
   (`composite_shared(gather=True)`) reads no records: its keys' values are Gaussians, each projected
   into the tile's view by the lane that gathers it, and `write_splats` writes keys only.

Support. A Gaussian touches a pixel only where d^T conic d <= 9 (3 sigma) and
alpha >= 1/255, i.e. inside the ellipse d^T conic d <= min(9, 2 ln(255 o)).
Candidate tiles are those holding the pixel centres of the ellipse's bounding
box (half widths r sqrt(Sigma'_xx), r sqrt(Sigma'_yy), widened by the
compositors' `cull_reach` margin); a Gaussian whose box holds no pixel centre
(a sub-pixel splat between centres) is dropped, and a tile is kept only if the ellipse
reaches it: min over the tile's pixel-centre rectangle of d^T conic d is
<= r^2 (`rect_min_quadratic`, exact for a convex quadratic: 0 inside, else
the least of its four edge minima). Long thin splats at an angle then bin to
the tiles they cross, not their whole box. The image does not depend on the
tiling and equals a per-pixel reference compositor.

`write_splats` writes exactly the key count `count_splats` gave (any key it
could not place goes to a spare tile past the last, which nothing reads), so
the two passes can never disagree about where a record's keys go. A render
without the host sync sorts a reserved number of keys; `pad_keys` sends
those past the device's count to the spare tile.
"""

import math
from typing import Any

import warp as wp

TILE_SIZE = 16
DEPTH_KEY_MAX = 4.0e9  # the depth key's range: below 2^32 and exactly representable in float32
DEPTH_KEY_BITS = 16  # the fewest of its top bits the sort may use (see depth_key)

SH_C0 = wp.constant(0.28209479177387814)
SH_C1 = wp.constant(0.4886025119029199)
SH_C2_0 = wp.constant(1.0925484305920792)
SH_C2_1 = wp.constant(-1.0925484305920792)
SH_C2_2 = wp.constant(0.31539156525252005)
SH_C2_3 = wp.constant(-1.0925484305920792)
SH_C2_4 = wp.constant(0.5462742152960396)
SH_C3_0 = wp.constant(-0.5900435899266435)
SH_C3_1 = wp.constant(2.890611442640554)
SH_C3_2 = wp.constant(-0.4570457994644658)
SH_C3_3 = wp.constant(0.3731763325901154)
SH_C3_4 = wp.constant(-0.4570457994644658)
SH_C3_5 = wp.constant(1.445305721320277)
SH_C3_6 = wp.constant(-0.5900435899266435)


@wp.func
def sh_colour(sh: wp.array2d(dtype=wp.vec3), g: int, degree: int, d: wp.vec3) -> wp.vec3:
    """max(0, sum_k c_k Y_k(d) + 0.5) for unit direction d."""
    c = SH_C0 * sh[g, 0]
    if degree > 0:
        x = d[0]
        y = d[1]
        z = d[2]
        c = c - SH_C1 * y * sh[g, 1] + SH_C1 * z * sh[g, 2] - SH_C1 * x * sh[g, 3]
        if degree > 1:
            xx = x * x
            yy = y * y
            zz = z * z
            c = (
                c
                + SH_C2_0 * x * y * sh[g, 4]
                + SH_C2_1 * y * z * sh[g, 5]
                + SH_C2_2 * (2.0 * zz - xx - yy) * sh[g, 6]
                + SH_C2_3 * x * z * sh[g, 7]
                + SH_C2_4 * (xx - yy) * sh[g, 8]
            )
            if degree > 2:
                c = (
                    c
                    + SH_C3_0 * y * (3.0 * xx - yy) * sh[g, 9]
                    + SH_C3_1 * x * y * z * sh[g, 10]
                    + SH_C3_2 * y * (4.0 * zz - xx - yy) * sh[g, 11]
                    + SH_C3_3 * z * (2.0 * zz - 3.0 * xx - 3.0 * yy) * sh[g, 12]
                    + SH_C3_4 * x * (4.0 * zz - xx - yy) * sh[g, 13]
                    + SH_C3_5 * z * (xx - yy) * sh[g, 14]
                    + SH_C3_6 * x * (xx - 3.0 * yy) * sh[g, 15]
                )
    return wp.vec3(wp.max(c[0] + 0.5, 0.0), wp.max(c[1] + 0.5, 0.0), wp.max(c[2] + 0.5, 0.0))


@wp.func
def quat_rotation(q: wp.vec4) -> wp.mat33:
    """R(q) for a unit quaternion stored (w, x, y, z)."""
    w = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    return wp.mat33(
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
        2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
        2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y),
    )  # fmt: skip


@wp.func
def cull_reach(extent: float) -> float:
    """A support box's half width widened by 1 % + 0.1 px against rounding in the conic (the cull's margin:
    thin splats' float32 alpha reaches at most 5e-4 of a half width beyond the box, tools/cull_stats.py --edges)."""
    return extent * 1.01 + 0.1


@wp.func
def pixel_span(centre: float, half: float, size: int) -> wp.vec2i:
    """Inclusive pixel-index range [lo, hi] whose centres j + 1/2 lie in [centre - g, centre + g], g =
    `cull_reach(half)` (the compositors' margin), clamped to [-1, size]; lo > hi where no centre does."""
    g = cull_reach(half)
    lo = wp.clamp(wp.ceil(centre - g - 0.5), -1.0, float(size))
    hi = wp.clamp(wp.floor(centre + g - 0.5), -1.0, float(size))
    return wp.vec2i(int(lo), int(hi))


@wp.struct
class Optics:
    """Pinhole intrinsics, image size and depth range, shared by every view of a batch."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    near: float
    far: float
    tile: int  # tile side in pixels (16 by default, as 3DGS)


@wp.func
def camera_centre(vm: wp.mat44) -> wp.vec3:
    """-R^T t of camera-from-world [R | t]."""
    r_t = wp.mat33(vm[0, 0], vm[1, 0], vm[2, 0], vm[0, 1], vm[1, 1], vm[2, 1], vm[0, 2], vm[1, 2], vm[2, 2])
    return -(r_t * wp.vec3(vm[0, 3], vm[1, 3], vm[2, 3]))


@wp.func
def chunk_drawn(cell: wp.vec3, range2: wp.vec2, vm: wp.mat44) -> bool:
    """Level of detail: whether a chunk whose cell is centred at `cell` is drawn in view vm, i.e. whether the
    squared distance from the camera centre to the cell lies in [range2.x, range2.y) (the renderer gives each
    level of a cell the band of distances at which that level is the one drawn; (-1, inf) without LOD)."""
    d2 = wp.length_sq(cell - camera_centre(vm))
    return d2 >= range2[0] and d2 < range2[1]


@wp.struct
class Splat2D:
    """One Gaussian projected into one view."""

    mean2d: wp.vec2
    conic: wp.vec3
    depth: float
    rect: wp.vec4i  # tile range x0, y0, x1, y1 (inclusive) of the support's bounding box
    r2: float  # support: d^T conic d <= r2
    extent: wp.vec2  # the support's half widths in pixels, r sqrt(Sigma'_xx), r sqrt(Sigma'_yy)
    ntiles: int  # tiles of rect the support reaches; 0 when culled


@wp.func
def rect_min_quadratic(q: wp.vec3, x0: float, x1: float, y0: float, y1: float) -> float:
    """min of q0 x^2 + 2 q1 x y + q2 y^2 (positive definite) over [x0, x1] x [y0, y1]."""
    if x0 <= 0.0 and 0.0 <= x1 and y0 <= 0.0 and 0.0 <= y1:
        return 0.0
    best = float(1.0e30)
    for e in range(2):
        x = x0
        if e == 1:
            x = x1
        y = wp.clamp(-q[1] * x / q[2], y0, y1)  # argmin over the vertical edge at x
        best = wp.min(best, q[0] * x * x + 2.0 * q[1] * x * y + q[2] * y * y)
        y = y0
        if e == 1:
            y = y1
        x = wp.clamp(-q[1] * y / q[0], x0, x1)  # and over the horizontal edge at y
        best = wp.min(best, q[0] * x * x + 2.0 * q[1] * x * y + q[2] * y * y)
    return best


@wp.func
def splat_reaches_tile(p: Splat2D, tx: int, ty: int, cam: Optics) -> bool:
    """Whether the support d^T conic d <= r2 holds at some pixel centre of tile (tx, ty), with a small margin."""
    t = cam.tile
    x0 = float(tx * t) + 0.5 - p.mean2d[0]
    x1 = float(wp.min(tx * t + t, cam.width) - 1) + 0.5 - p.mean2d[0]
    y0 = float(ty * t) + 0.5 - p.mean2d[1]
    y1 = float(wp.min(ty * t + t, cam.height) - 1) + 0.5 - p.mean2d[1]
    return rect_min_quadratic(p.conic, x0, x1, y0, y1) <= p.r2 * 1.0001 + 1.0e-4


@wp.func
def frustum_limits(cam: Optics) -> wp.vec4:
    """(x+, x-, y+, y-): the tangents 1.3x the frustum to which the mean's direction is clamped for J."""
    return wp.vec4(
        (float(cam.width) - cam.cx) / cam.fx + 0.3 * float(cam.width) / cam.fx,
        cam.cx / cam.fx + 0.3 * float(cam.width) / cam.fx,
        (float(cam.height) - cam.cy) / cam.fy + 0.3 * float(cam.height) / cam.fy,
        cam.cy / cam.fy + 0.3 * float(cam.height) / cam.fy,
    )


@wp.func
def screen_covariance(t: wp.vec3, inv_z: float, cov_a: wp.vec3, cov_b: wp.vec3, vm: wp.mat44, cam: Optics, lim: wp.vec4) -> wp.vec3:
    """(a, b, c) of Sigma' = J W Sigma W^T J^T + 0.3 I = [[a, b], [b, c]] at camera-space mean t (inv_z = 1 / t_z),
    from the two rows of T = J W (the third row of J is zero), J's direction clamped to `frustum_limits`."""
    jx = wp.clamp(t[0] * inv_z, -lim[1], lim[0])
    jy = wp.clamp(t[1] * inv_z, -lim[3], lim[2])
    w0 = wp.vec3(vm[0, 0], vm[0, 1], vm[0, 2])
    w1 = wp.vec3(vm[1, 0], vm[1, 1], vm[1, 2])
    w2 = wp.vec3(vm[2, 0], vm[2, 1], vm[2, 2])
    t0 = (cam.fx * inv_z) * (w0 - jx * w2)
    t1 = (cam.fy * inv_z) * (w1 - jy * w2)
    sig = wp.mat33(cov_a[0], cov_a[1], cov_a[2], cov_a[1], cov_b[0], cov_b[1], cov_a[2], cov_b[1], cov_b[2])
    st0 = sig * t0
    st1 = sig * t1
    return wp.vec3(wp.dot(t0, st0) + 0.3, wp.dot(t0, st1), wp.dot(t1, st1) + 0.3)


@wp.func
def camera_point(mu: wp.vec3, vm: wp.mat44) -> wp.vec3:
    """t = W mu + w: the mean in camera space."""
    return wp.vec3(
        vm[0, 0] * mu[0] + vm[0, 1] * mu[1] + vm[0, 2] * mu[2] + vm[0, 3],
        vm[1, 0] * mu[0] + vm[1, 1] * mu[1] + vm[1, 2] * mu[2] + vm[1, 3],
        vm[2, 0] * mu[0] + vm[2, 1] * mu[1] + vm[2, 2] * mu[2] + vm[2, 3],
    )


@wp.func
def project_one(
    mu: wp.vec3,
    cov_a: wp.vec3,
    cov_b: wp.vec3,
    s_max: float,
    o: float,
    r2: float,
    vm: wp.mat44,
    cam: Optics,
    count_tiles: bool,
) -> Splat2D:
    """EWA projection of one Gaussian (3-D covariance rows (xx, xy, xz), (yy, yz, zz), largest scale s_max,
    opacity o, support r2 = `support_r2(o)`); ntiles = 0 if it is culled or touches no pixel. count_tiles False:
    a kept Gaussian whose box spans two or more tiles both ways gets ntiles 1 instead of its count of the tiles
    its ellipse reaches (`write_splats`, whose members `count_splats` already found shown, tests each tile as it
    writes its key)."""
    fx = cam.fx
    fy = cam.fy
    cx = cam.cx
    cy = cam.cy
    width = cam.width
    height = cam.height
    out = Splat2D()
    out.ntiles = 0
    t = camera_point(mu, vm)
    tz = t[2]
    if tz <= cam.near or tz > cam.far or o < 1.0 / 255.0:
        return out
    inv_z = 1.0 / tz
    u = fx * t[0] * inv_z + cx
    w = fy * t[1] * inv_z + cy

    lim = frustum_limits(cam)  # so |J row| <= f / z sqrt(1 + lim^2)
    # Cheap cull first: the support's half width is at most sqrt(r2 (|J row|^2 s_max^2 + 0.3)).
    lx = wp.max(lim[1], lim[0])
    ly = wp.max(lim[3], lim[2])
    bound_x = wp.sqrt(r2 * (fx * fx * inv_z * inv_z * (1.0 + lx * lx) * s_max * s_max + 0.3)) + 0.01
    bound_y = wp.sqrt(r2 * (fy * fy * inv_z * inv_z * (1.0 + ly * ly) * s_max * s_max + 0.3)) + 0.01
    if u + bound_x < -0.5 or u - bound_x > float(width) + 0.5 or w + bound_y < -0.5 or w - bound_y > float(height) + 0.5:
        return out

    q = screen_covariance(t, inv_z, cov_a, cov_b, vm, cam, lim)
    a = q[0]
    b = q[1]
    c = q[2]
    det = a * c - b * b
    if det <= 0.0:
        return out

    # Support ellipse d^T conic d <= r2 and its bounding box in pixels, then in tiles.
    half_x = wp.sqrt(r2 * a)
    half_y = wp.sqrt(r2 * c)
    span_x = pixel_span(u, half_x, width)
    span_y = pixel_span(w, half_y, height)
    # no pixel centre within the widened box (a sub-pixel splat between centres), or none in the image
    if span_x[0] > span_x[1] or span_y[0] > span_y[1] or span_x[1] < 0 or span_x[0] > width - 1 or span_y[1] < 0 or span_y[0] > height - 1:
        return out
    tx0 = wp.max(span_x[0], 0) // cam.tile
    tx1 = wp.min(span_x[1], width - 1) // cam.tile
    ty0 = wp.max(span_y[0], 0) // cam.tile
    ty1 = wp.min(span_y[1], height - 1) // cam.tile
    out.mean2d = wp.vec2(u, w)
    out.conic = wp.vec3(c / det, -b / det, a / det)
    out.depth = tz
    out.rect = wp.vec4i(tx0, ty0, tx1, ty1)
    out.r2 = r2
    out.extent = wp.vec2(half_x, half_y)
    if not count_tiles:
        out.ntiles = 1
    elif tx1 > tx0 and ty1 > ty0:  # a box one tile wide or tall is all reached: test only 2-D boxes
        n = int(0)
        for tile_y in range(ty0, ty1 + 1):
            for tile_x in range(tx0, tx1 + 1):
                if splat_reaches_tile(out, tile_x, tile_y, cam):
                    n += 1
        out.ntiles = n
    else:
        out.ntiles = (tx1 - tx0 + 1) * (ty1 - ty0 + 1)
    return out


@wp.func
def support_r2(o: float) -> float:
    """r^2 = min(9, 2 ln(255 o)): the support d^T conic d <= r^2 holds where d^T conic d <= 9 (3 sigma) and
    o exp(-d^T conic d / 2) >= 1/255."""
    return wp.min(9.0, 2.0 * wp.log(255.0 * o))


@wp.kernel
def gaussian_covariances(
    quats: wp.array(dtype=wp.vec4),
    scales: wp.array(dtype=wp.vec3),
    opacities: wp.array(dtype=float),
    cov_a: wp.array(dtype=wp.vec3),
    cov_b: wp.array(dtype=wp.vec3),
    s_max: wp.array(dtype=float),
    r2: wp.array(dtype=float),
):
    """Sigma = R S S^T R^T once per Gaussian, as rows (xx, xy, xz), (yy, yz, zz), its largest scale and its
    support r^2 (`support_r2`: a log a Gaussian here instead of one a projection)."""
    g = wp.tid()
    r2[g] = support_r2(opacities[g])
    s = scales[g]
    m = quat_rotation(quats[g]) * wp.diag(s)
    sig = m * wp.transpose(m)
    cov_a[g] = wp.vec3(sig[0, 0], sig[0, 1], sig[0, 2])
    cov_b[g] = wp.vec3(sig[1, 1], sig[1, 2], sig[2, 2])
    s_max[g] = wp.max(wp.max(wp.abs(s[0]), wp.abs(s[1])), wp.abs(s[2]))


@wp.kernel
def gaussian_rows(
    means: wp.array(dtype=wp.vec3),
    cov_a: wp.array(dtype=wp.vec3),
    cov_b: wp.array(dtype=wp.vec3),
    opacities: wp.array(dtype=float),
    r2: wp.array(dtype=float),
    sh: wp.array2d(dtype=wp.vec3),
    rows: wp.array2d(dtype=wp.vec4),
):
    """Gaussian g as one 64-byte row of four float4s, what `gaussian_row_packed` reads: (mu, o), (cov_a, r^2),
    (cov_b, 0) and (c, 0) with c its colour at SH degree 0 (`sh_colour`; no view dependence there)."""
    g = wp.tid()
    mu = means[g]
    a = cov_a[g]
    b = cov_b[g]
    c = sh_colour(sh, g, 0, wp.vec3(0.0, 0.0, 1.0))
    rows[g, 0] = wp.vec4(mu[0], mu[1], mu[2], opacities[g])
    rows[g, 1] = wp.vec4(a[0], a[1], a[2], r2[g])
    rows[g, 2] = wp.vec4(b[0], b[1], b[2], 0.0)
    rows[g, 3] = wp.vec4(c[0], c[1], c[2], 0.0)


@wp.func
def chunk_outside_view(centre: wp.vec3, radius: float, s_max: float, vm: wp.mat44, cam: Optics) -> bool:
    """Whether no Gaussian with mean within `radius` of `centre` and scales <= s_max can pass
    `project_one`'s cheap cull in this view: the ball lies beyond a side plane widened by the
    largest support half width any member could have there (or wholly outside [near, far])."""
    cz = vm[2, 0] * centre[0] + vm[2, 1] * centre[1] + vm[2, 2] * centre[2] + vm[2, 3]
    if cz + radius <= cam.near or cz - radius > cam.far:
        return True
    cx_ = vm[0, 0] * centre[0] + vm[0, 1] * centre[1] + vm[0, 2] * centre[2] + vm[0, 3]
    cy_ = vm[1, 0] * centre[0] + vm[1, 1] * centre[1] + vm[1, 2] * centre[2] + vm[1, 3]
    width = float(cam.width)
    height = float(cam.height)
    lx = wp.max(cam.cx / cam.fx, (width - cam.cx) / cam.fx) + 0.3 * width / cam.fx
    ly = wp.max(cam.cy / cam.fy, (height - cam.cy) / cam.fy) + 0.3 * height / cam.fy
    z_min = wp.max(cz - radius, cam.near)
    grow = s_max * s_max / (z_min * z_min)
    bx = (wp.sqrt(9.0 * (cam.fx * cam.fx * (1.0 + lx * lx) * grow + 0.3)) + 0.01) / cam.fx
    by = (wp.sqrt(9.0 * (cam.fy * cam.fy * (1.0 + ly * ly) * grow + 0.3)) + 0.01) / cam.fy
    # culled members have t_x / t_z < x_lo, > x_hi, and so on; the ball is past a plane k z = x
    x_lo = (-0.5 - cam.cx) / cam.fx - bx
    x_hi = (width + 0.5 - cam.cx) / cam.fx + bx
    y_lo = (-0.5 - cam.cy) / cam.fy - by
    y_hi = (height + 0.5 - cam.cy) / cam.fy + by
    r = radius * 1.0001 + 1.0e-6
    if cx_ - x_lo * cz < -r * wp.sqrt(1.0 + x_lo * x_lo):
        return True
    if cx_ - x_hi * cz > r * wp.sqrt(1.0 + x_hi * x_hi):
        return True
    if cy_ - y_lo * cz < -r * wp.sqrt(1.0 + y_lo * y_lo):
        return True
    if cy_ - y_hi * cz > r * wp.sqrt(1.0 + y_hi * y_hi):
        return True
    return False


@wp.func
def depth_key(z: float, cam: Optics) -> wp.int64:
    """ln(z / near) / ln(far / near) scaled to [0, DEPTH_KEY_MAX]: monotone in z, a relative step."""
    q = wp.log(z / cam.near) * (DEPTH_KEY_MAX / wp.log(cam.far / cam.near))
    return wp.int64(wp.clamp(q, 0.0, DEPTH_KEY_MAX))


@wp.func
def sort_key(keys: wp.array(dtype=Any), tile: int, depth_q: wp.int64, depth_bits: int):
    """tile << D | depth_q >> (32 - D) in the keys' type, D = depth_bits (32 for int64 keys: tile * 2^32 + depth_q)."""
    return (keys.dtype(tile) << keys.dtype(depth_bits)) | keys.dtype(depth_q >> wp.int64(32 - depth_bits))


@wp.func
def key_tile(keys: wp.array(dtype=Any), k: int, depth_bits: int) -> int:
    """The tile of key k."""
    return int(keys[k] >> keys.dtype(depth_bits))


@wp.struct
class Splats:
    """A renderer's Gaussians (in chunk order: Morton, and level and cell with the LOD) as the binning kernels
    read them: 3-D covariance rows (xx, xy, xz), (yy, yz, zz), largest scale, opacity, SH coefficients; and
    chunk c = Gaussians [chunk_start[c], chunk_start[c + 1]), its bounding ball (centre, radius, largest
    scale), its LOD cell centre and the band of squared camera distances at which it is drawn."""

    means: wp.array(dtype=wp.vec3)
    cov_a: wp.array(dtype=wp.vec3)
    cov_b: wp.array(dtype=wp.vec3)
    s_max: wp.array(dtype=float)
    opacities: wp.array(dtype=float)
    r2: wp.array(dtype=float)
    sh: wp.array2d(dtype=wp.vec3)
    sh_degree: int
    rows: wp.array2d(dtype=wp.vec4)  # (G, 4): the gathering compositor's packed Gaussians (`gaussian_rows`)
    chunk_start: wp.array(dtype=int)
    chunk_centre: wp.array(dtype=wp.vec3)
    chunk_radius: wp.array(dtype=float)
    chunk_s_max: wp.array(dtype=float)
    chunk_cell: wp.array(dtype=wp.vec3)
    chunk_range2: wp.array(dtype=wp.vec2)


@wp.func
def chunk_shown(s: Splats, c: int, vm: wp.mat44, cam: Optics) -> bool:
    """Whether view vm draws chunk c at all: its level of detail is the one drawn in its cell (`chunk_drawn`)
    and its bounding ball is not out of view (`chunk_outside_view`)."""
    return chunk_drawn(s.chunk_cell[c], s.chunk_range2[c], vm) and not chunk_outside_view(s.chunk_centre[c], s.chunk_radius[c], s.chunk_s_max[c], vm, cam)


@wp.func
def project_member(s: Splats, g: int, vm: wp.mat44, cam: Optics) -> Splat2D:
    """`project_one` of Gaussian g, its tiles counted."""
    return project_one(s.means[g], s.cov_a[g], s.cov_b[g], s.s_max[g], s.opacities[g], s.r2[g], vm, cam, True)


@wp.kernel
def chunk_visibility(s: Splats, viewmats: wp.array(dtype=wp.mat44), cam: Optics, drawn_flags: wp.array(dtype=int)):
    """drawn_flags[v C + c] = 1 where view v draws chunk c at all (`chunk_shown`), else 0; dim (V, C)."""
    v, c = wp.tid()
    flag = int(0)
    if chunk_shown(s, c, viewmats[v], cam):
        flag = 1
    drawn_flags[v * s.chunk_centre.shape[0] + c] = flag


@wp.kernel
def compact_drawn(drawn_flags: wp.array(dtype=int), drawn_ends: wp.array(dtype=int), drawn: wp.array(dtype=int)):
    """drawn[j] = the j-th (view, chunk) pair v C + c with a flag, in order (drawn_ends: the flags' inclusive scan)."""
    i = wp.tid()
    if drawn_flags[i] != 0:
        drawn[drawn_ends[i] - 1] = i


@wp.kernel
def count_splats(
    s: Splats,
    viewmats: wp.array(dtype=wp.mat44),
    cam: Optics,
    drawn: wp.array(dtype=int),
    drawn_ends: wp.array(dtype=int),
    counts: wp.array(dtype=wp.vec2i),
    shown_members: wp.array(dtype=int),
):
    """counts[j] = (Gaussians shown, tiles they touch) of the j-th drawn (view, chunk) pair drawn[j] = v C + c, and
    shown_members[j] the bit mask of which of its first 32 members are shown (`write_splats` projects only those);
    (0, 0) past the last drawn pair. dim V C.

    The renderer orders the Gaussians along a Morton curve so a chunk is compact; only the pairs
    `chunk_visibility` found drawn are counted, packed at the front, so the threads of a GPU warp either all
    project members or all stop at once (one thread per pair had 92 % of them stop at the chunk test with
    the 2 px LOD, beside neighbours looping over their members)."""
    j = wp.tid()
    if j >= drawn_ends[drawn_ends.shape[0] - 1]:
        counts[j] = wp.vec2i(0, 0)
        shown_members[j] = 0
        return
    n_chunks = s.chunk_centre.shape[0]
    i = drawn[j]
    v = i // n_chunks
    c = i - v * n_chunks
    vm = viewmats[v]
    shown = int(0)
    tiles = int(0)
    mask = int(0)
    first = s.chunk_start[c]
    for g in range(first, s.chunk_start[c + 1]):
        p = project_member(s, g, vm, cam)
        if p.ntiles > 0:
            shown += 1
            tiles += p.ntiles
            if g - first < 32:
                mask = mask | (1 << (g - first))
    counts[j] = wp.vec2i(shown, tiles)
    shown_members[j] = mask


@wp.func
def write_splat(
    records: wp.array2d(dtype=float), keys: wp.array(dtype=Any), values: wp.array(dtype=int), staged_keys: Any, staged_values: Any, staged: bool,
    lo: int, rec: int, off: int, stop: int, p: Splat2D, s: Splats, g: int, centre: wp.vec3, gather: int, base: int, tiles_x: int, cam: Optics,
    depth_bits: int,
) -> int:
    """Record `rec` of shown Gaussian g (its SH colour along mu - centre, the camera centre), and one key (`sort_key`
    of the global tile and the depth key) per tile its ellipse reaches from slot `off` on (none at or past `stop`),
    each key's value rec; returns the next free key slot. gather != 0 (a renderer whose compositor projects the
    Gaussians itself, `composite_shared(gather=True)`): no record, each key's value g. The keys go through
    `put_key` (staged: into the block's tiles at slot - lo; else the arrays themselves, passed as both)."""
    value = rec
    if gather != 0:
        value = g
    else:
        write_record(records, rec, p, s.opacities[g], sh_colour(s.sh, g, s.sh_degree, wp.normalize(s.means[g] - centre)))
    depth_q = depth_key(p.depth, cam)
    r = p.rect
    k = off
    for ty in range(r[1], r[3] + 1):
        for tx in range(r[0], r[2] + 1):
            if k < stop and (r[2] == r[0] or r[3] == r[1] or splat_reaches_tile(p, tx, ty, cam)):
                put_key(keys, values, staged_keys, staged_values, staged, lo, k, sort_key(keys, base + ty * tiles_x + tx, depth_q, depth_bits), value)
                k += 1
    return k


@wp.func
def put_key(keys: wp.array(dtype=Any), values: wp.array(dtype=int), staged_keys: Any, staged_values: Any, staged: bool, lo: int, k: int, key: Any,
            value: int):
    """Key slot k: into the block's shared tiles at k - lo where staged, else straight into the arrays."""
    if staged:
        staged_keys[k - lo] = key
        staged_values[k - lo] = value
    else:
        keys[k] = key
        values[k] = value


@wp.func
def write_pair(
    s: Splats, viewmats: wp.array(dtype=wp.mat44), cam: Optics, tiles_x: int, tiles_per_view: int, j: int, drawn: wp.array(dtype=int),
    counts: wp.array(dtype=wp.vec2i), shown_members: wp.array(dtype=int), ends: wp.array(dtype=wp.vec2i), record_limit: int, key_limit: int,
    depth_bits: int, gather: int, records: wp.array2d(dtype=float), keys: wp.array(dtype=Any), values: wp.array(dtype=int), staged_keys: Any,
    staged_values: Any, staged: bool, lo: int,
):
    """`write_splats`' work for the j-th drawn pair: its shown members' records and keys at its scanned slots
    (keys through `put_key`), the spare tile's keys in any slots left."""
    cnt = counts[j]
    if cnt[0] > 0:
        n_chunks = s.chunk_centre.shape[0]
        i = drawn[j]
        v = i // n_chunks
        c = i - v * n_chunks
        vm = viewmats[v]
        e = ends[j]
        rec = e[0] - cnt[0]
        rec_stop = wp.min(e[0], record_limit)
        off = e[1] - cnt[1]
        stop = wp.min(e[1], key_limit)
        base = v * tiles_per_view
        centre = camera_centre(vm)  # view-dependent colour along mu - camera centre
        first = s.chunk_start[c]
        mask = shown_members[j]
        for g in range(first, s.chunk_start[c + 1]):
            masked = g - first < 32  # shown where its mask bit is set: its tiles are tested as its keys are written
            if masked and ((mask >> (g - first)) & 1) == 0:
                continue
            p = project_one(s.means[g], s.cov_a[g], s.cov_b[g], s.s_max[g], s.opacities[g], s.r2[g], vm, cam, not masked)
            if p.ntiles > 0 and rec < rec_stop:
                off = write_splat(records, keys, values, staged_keys, staged_values, staged, lo, rec, off, stop, p, s, g, centre, gather, base, tiles_x,
                                  cam, depth_bits)
                rec += 1
        spare = sort_key(keys, viewmats.shape[0] * tiles_per_view, wp.int64(0), depth_bits)
        while off < stop:  # only if this pass found fewer tiles than count_splats did (or records hit their limit)
            put_key(keys, values, staged_keys, staged_values, staged, lo, off, spare, 0)
            off += 1


@wp.kernel
def write_splats(
    s: Splats,
    viewmats: wp.array(dtype=wp.mat44),
    cam: Optics,
    tiles_x: int,
    tiles_per_view: int,
    drawn: wp.array(dtype=int),
    drawn_ends: wp.array(dtype=int),
    counts: wp.array(dtype=wp.vec2i),
    shown_members: wp.array(dtype=int),
    ends: wp.array(dtype=wp.vec2i),
    record_limit: int,
    key_limit: int,
    depth_bits: int,
    gather: int,
    records: wp.array2d(dtype=float),
    keys: wp.array(dtype=Any),
    values: wp.array(dtype=int),
):
    """Write the records of the j-th drawn (view v, chunk c) pair's shown Gaussians at its scanned slots, and one
    sort key per touched tile; dim V C (threads past the last drawn pair return at once).

    Only the members `count_splats` found shown are projected again (members past the 32nd always are).
    ends is the inclusive scan of counts, so the chunk's records go to
    [ends.x - counts.x, ends.x) and its keys to [ends.y - counts.y, ends.y).
    Key = global tile * 2^32 + quantised depth. Nothing is written at or past
    record_limit / key_limit (the buffers' sizes; a render that needs more is
    incomplete and its caller renders again with larger buffers).
    gather 1: no records (nor their SH colours), each key's value the Gaussian's index (`write_splat`).
    """
    j = wp.tid()
    if j < drawn_ends[drawn_ends.shape[0] - 1]:
        write_pair(s, viewmats, cam, tiles_x, tiles_per_view, j, drawn, counts, shown_members, ends, record_limit, key_limit, depth_bits, gather,
                   records, keys, values, keys, values, False, 0)


@wp.kernel
def bin_splats_serial(
    s: Splats,
    viewmats: wp.array(dtype=wp.mat44),
    cam: Optics,
    tiles_x: int,
    tiles_per_view: int,
    record_limit: int,
    key_limit: int,
    depth_bits: int,
    gather: int,
    records: wp.array2d(dtype=float),
    keys: wp.array(dtype=Any),
    values: wp.array(dtype=int),
    totals: wp.array(dtype=wp.int64),
):
    """`count_splats` and `write_splats` in one pass on one thread (CPUs, where a launch runs on one thread
    anyway): every Gaussian is projected once, and its record and keys land where the two passes' scan puts
    them (views in order, then chunks, then Gaussians). totals = (records, keys) needed, counted in full;
    nothing is written at or past record_limit / key_limit (then the caller runs it again with larger buffers).
    gather 1: keys whose values are the Gaussians' indices, no records (`write_splats`)."""
    rec = wp.int64(0)
    off = wp.int64(0)
    for v in range(viewmats.shape[0]):
        vm = viewmats[v]
        base = v * tiles_per_view
        centre = camera_centre(vm)
        for c in range(s.chunk_centre.shape[0]):
            if chunk_shown(s, c, vm, cam):
                for g in range(s.chunk_start[c], s.chunk_start[c + 1]):
                    p = project_member(s, g, vm, cam)
                    if p.ntiles > 0:
                        if (gather != 0 or rec < wp.int64(record_limit)) and off + wp.int64(p.ntiles) <= wp.int64(key_limit):
                            write_splat(records, keys, values, keys, values, False, 0, int(rec), int(off), key_limit, p, s, g, centre, gather, base,
                                        tiles_x, cam, depth_bits)
                        rec += wp.int64(1)
                        off += wp.int64(p.ntiles)
    totals[0] = rec
    totals[1] = off


@wp.kernel
def pad_keys(ends: wp.array(dtype=wp.vec2i), num_tiles: int, depth_bits: int, keys: wp.array(dtype=Any), values: wp.array(dtype=int)):
    """Keys at and past the scanned total (the last entry of ends) go to the spare tile `num_tiles`, which sorts last."""
    k = wp.tid()
    if k >= ends[ends.shape[0] - 1][1]:
        keys[k] = sort_key(keys, num_tiles, wp.int64(0), depth_bits)
        values[k] = 0


@wp.kernel
def tile_ranges(
    keys: wp.array(dtype=Any),
    count: int,
    depth_bits: int,
    tile_start: wp.array(dtype=int),
    tile_end: wp.array(dtype=int),
):
    """[tile_start, tile_end) of each global tile in the sorted key list (both zeroed by the caller)."""
    k = wp.tid()
    tile = key_tile(keys, k, depth_bits)
    if k == 0:
        tile_start[tile] = 0
    else:
        if key_tile(keys, k - 1, depth_bits) != tile:
            tile_start[tile] = k
    if k == count - 1:
        tile_end[tile] = count
    else:
        if key_tile(keys, k + 1, depth_bits) != tile:
            tile_end[tile] = k + 1


# Packed records: REC_FIELDS floats per (view, Gaussian) kept, one row per field of a (REC_FIELDS, R) array:
# neighbouring threads of write_splats write neighbouring records, so a field's stores land together
# (a record per row was 2.6 ms slower to write at 512 views of 200k splats on an H100, BENCHMARKS.md).
REC_MEAN = 0  # mean2d x, y
REC_CONIC = 2  # conic a, b, c
REC_OPACITY = 5
REC_COLOUR = 6  # r, g, b
REC_DEPTH = 9
REC_EXTENT = 10  # support half widths x, y (the tile compositor's pixel boxes)
REC_FIELDS = 12
REC_BLEND = wp.constant(10)  # the fields blending reads (all but the extent; the per-pixel compositor's renderers keep only these rows)


@wp.func
def write_record(records: wp.array2d(dtype=float), r: int, p: Splat2D, o: float, colour: wp.vec3):
    records[0, r] = p.mean2d[0]
    records[1, r] = p.mean2d[1]
    records[2, r] = p.conic[0]
    records[3, r] = p.conic[1]
    records[4, r] = p.conic[2]
    records[5, r] = o
    records[6, r] = colour[0]
    records[7, r] = colour[1]
    records[8, r] = colour[2]
    records[9, r] = p.depth
    if records.shape[0] > REC_EXTENT:  # only the tile compositor reads the extent (renderers of the others omit its rows)
        records[10, r] = p.extent[0]
        records[11, r] = p.extent[1]


@wp.func
def splat_alpha(mx: float, my: float, qa: float, qb: float, qc: float, o: float, px: float, py: float) -> float:
    """alpha = min(0.99, o exp(-sigma)) at pixel centre (px, py), sigma = 1/2 d^T conic d, d = (px, py) - mean;
    0 outside the support (sigma > 4.5, i.e. beyond 3 sigma, or alpha < 1/255)."""
    dx = px - mx
    dy = py - my
    sigma = 0.5 * (qa * dx * dx + qc * dy * dy) + qb * dx * dy
    if sigma < 0.0 or sigma > 4.5:
        return 0.0
    alpha = wp.min(0.99, o * wp.exp(-sigma))
    if alpha < 1.0 / 255.0:
        return 0.0
    return alpha


@wp.func
def finish_pixel(
    v: int, i: int, j: int, col: wp.vec3, dep: float, trans: float, background: wp.vec3,
    rgb: wp.array4d(dtype=float), alpha_out: wp.array3d(dtype=float), depth_out: wp.array3d(dtype=float),
):
    """Write C + T background (clamped to 1), alpha = 1 - T and the alpha-normalised depth."""
    out = col + trans * background
    rgb[v, i, j, 0] = wp.min(out[0], 1.0)
    rgb[v, i, j, 1] = wp.min(out[1], 1.0)
    rgb[v, i, j, 2] = wp.min(out[2], 1.0)
    a = 1.0 - trans
    alpha_out[v, i, j] = a
    if a > 0.0:
        depth_out[v, i, j] = dep / a
    else:
        depth_out[v, i, j] = 0.0


@wp.func
def tile_pixel(tile: int, lane: int, tiles_x: int, tiles_per_view: int, tile_size: int) -> wp.vec3i:
    """(view, row, column) of pixel `lane` (row-major within the tile) of global tile `tile`."""
    v = tile // tiles_per_view
    local = tile - v * tiles_per_view
    ty = local // tiles_x
    tx = local - ty * tiles_x
    return wp.vec3i(v, ty * tile_size + lane // tile_size, tx * tile_size + lane % tile_size)


@wp.func
def in_image(pix: wp.vec3i, image: wp.array3d(dtype=float)) -> bool:
    """Whether pixel (view, row, column) lies inside a (V, H, W) image (a tile's last row or column may not)."""
    return pix[1] < image.shape[1] and pix[2] < image.shape[2]


@wp.func
def blend_pixel(
    v: int, i: int, j: int, tile: int,
    values: wp.array(dtype=int), tile_start: wp.array(dtype=int), tile_end: wp.array(dtype=int), records: wp.array2d(dtype=float),
    background: wp.vec3, rgb: wp.array4d(dtype=float), alpha_out: wp.array3d(dtype=float), depth_out: wp.array3d(dtype=float),
):
    """Front-to-back compositing of pixel (v, i, j) over the depth-sorted records of its tile."""
    px = float(j) + 0.5
    py = float(i) + 0.5
    trans = float(1.0)
    col = wp.vec3(0.0)
    dep = float(0.0)
    for k in range(tile_start[tile], tile_end[tile]):
        p = values[k]
        alpha = splat_alpha(records[0, p], records[1, p], records[2, p], records[3, p], records[4, p], records[5, p], px, py)
        if alpha == 0.0:
            continue
        next_trans = trans * (1.0 - alpha)
        if next_trans < 0.0001:
            break
        weight = alpha * trans
        col = col + weight * wp.vec3(records[6, p], records[7, p], records[8, p])
        dep = dep + weight * records[9, p]
        trans = next_trans
    finish_pixel(v, i, j, col, dep, trans, background, rgb, alpha_out, depth_out)


@wp.kernel
def composite_pixels(
    values: wp.array(dtype=int),
    tile_start: wp.array(dtype=int),
    tile_end: wp.array(dtype=int),
    records: wp.array2d(dtype=float),
    tiles_x: int,
    tiles_per_view: int,
    tile_size: int,
    background: wp.vec3,
    rgb: wp.array4d(dtype=float),
    alpha_out: wp.array3d(dtype=float),
    depth_out: wp.array3d(dtype=float),
):
    """One thread per pixel, dim (tiles, tile pixels): consecutive threads are pixels of one tile, so a GPU
    warp walks one list in step."""
    tile, lane = wp.tid()
    pix = tile_pixel(tile, lane, tiles_x, tiles_per_view, tile_size)
    if in_image(pix, alpha_out):
        blend_pixel(pix[0], pix[1], pix[2], tile, values, tile_start, tile_end, records, background, rgb, alpha_out, depth_out)


@wp.func
def support_box(mx: float, my: float, ex: float, ey: float, i0: int, i1: int, j0: int, j1: int) -> wp.vec4i:
    """(a0, a1, b0, b1): the rows a0..a1 and columns b0..b1 of pixels in [i0, i1] x [j0, j1] whose centres lie
    in a record's support box (mean mx, my, half widths ex, ey, 1e-3 px of slack): every pixel its alpha can
    reach (empty where a0 > a1 or b0 > b1)."""
    return wp.vec4i(
        wp.max(i0, int(wp.ceil(my - ey - 0.5 - 0.001))), wp.min(i1, int(wp.floor(my + ey - 0.5 + 0.001))),
        wp.max(j0, int(wp.ceil(mx - ex - 0.5 - 0.001))), wp.min(j1, int(wp.floor(mx + ex - 0.5 + 0.001))),
    )


_SHARED_KERNELS: dict = {}


@wp.func
def splat_alpha_select(mx: float, my: float, qa: float, qb: float, qc: float, o: float, px: float, py: float) -> float:
    """`splat_alpha` without branches (exp always evaluated, the cut-offs as one select): the same value, bit
    for bit; for the shared compositor, whose lanes would otherwise split on each cut-off."""
    dx = px - mx
    dy = py - my
    sigma = 0.5 * (qa * dx * dx + qc * dy * dy) + qb * dx * dy
    alpha = wp.min(0.99, o * wp.exp(-sigma))
    return wp.where(sigma < 0.0 or sigma > 4.5 or alpha < 1.0 / 255.0, 0.0, alpha)


@wp.func
def masked_blend(alpha: float, colour: wp.vec3, z: float, col: wp.vec3, dep: float, trans: float, done: int):
    """One front-to-back step by selects (no branch): C += alpha T c, depth += alpha T z, T *= 1 - alpha where
    alpha > 0 and the pixel is not done; done once T would fall below 1e-4 (that record not added).
    (col, dep, trans, done) after it."""
    next_trans = trans * (1.0 - alpha)
    live = done == 0 and alpha > 0.0
    stop = live and next_trans < 0.0001
    take = live and not stop
    weight = alpha * trans
    return (wp.where(take, col + weight * colour, col), wp.where(take, dep + weight * z, dep), wp.where(take, next_trans, trans),
            wp.where(stop, 1, done))


@wp.func
def blend_shared_pair(
    rec: Any, k: int, skip: bool, skip_b: bool, px: float, py: float, pxb: float, pyb: float,
    col: wp.vec3, dep: float, trans: float, done: int, col_b: wp.vec3, dep_b: float, trans_b: float, done_b: int,
):
    """`masked_blend` of record k of the shared compositor's (batch, 12) tile `rec` (`shared_row`'s order) into a lane's
    first pixel (centre px, py) unless skip and its second (pxb, pyb) unless skip_b, from one read of the record.
    (col, dep, trans, done, col_b, dep_b, trans_b, done_b) after it."""
    if not (skip and skip_b):
        mx = rec[k, 0]
        my = rec[k, 1]
        qa = rec[k, 4]
        qb = rec[k, 5]
        qc = rec[k, 6]
        o = rec[k, 7]
        colour = wp.vec3(rec[k, 8], rec[k, 9], rec[k, 10])
        z = rec[k, 11]
        if not skip:
            alpha = splat_alpha_select(mx, my, qa, qb, qc, o, px, py)
            col, dep, trans, done = masked_blend(alpha, colour, z, col, dep, trans, done)
        if not skip_b:
            alpha_b = splat_alpha_select(mx, my, qa, qb, qc, o, pxb, pyb)
            col_b, dep_b, trans_b, done_b = masked_blend(alpha_b, colour, z, col_b, dep_b, trans_b, done_b)
    return col, dep, trans, done, col_b, dep_b, trans_b, done_b


REC_SHARED = 12  # the shared compositor's floats a record (all of REC_FIELDS: 48-byte, 16-byte aligned rows)
RecordShared = wp.types.vector(length=REC_SHARED, dtype=float)  # one record's fields, in `shared_row`'s order


@wp.func
def shared_row(records: wp.array2d(dtype=float), r: int) -> RecordShared:
    """Record r as the shared compositor's row: (mean x, y, extent x, y | conic a, b, c, opacity | r, g, b, depth),
    so the cull's four fields are one 16-byte load and the blend's the next two."""
    return RecordShared(
        records[0, r], records[1, r], records[10, r], records[11, r],
        records[2, r], records[3, r], records[4, r], records[5, r],
        records[6, r], records[7, r], records[8, r], records[9, r],
    )


@wp.func
def gaussian_row(splats: Splats, g: int, viewmats: wp.array(dtype=wp.mat44), v: int, cam: Optics) -> RecordShared:
    """Gaussian g, which `write_splats` kept in view v, projected there as `shared_row` would read its record:
    `project_one`'s floats (the same `camera_point`, `screen_covariance` and expressions, without its culls and
    tiles; equal where the compiler contracts the two builds alike) and `sh_colour`. (The view matrix is read
    here, at each gather, rather than held through the blend loop: 16 registers.)"""
    vm = viewmats[v]
    mu = splats.means[g]
    t = camera_point(mu, vm)
    inv_z = 1.0 / t[2]
    q = screen_covariance(t, inv_z, splats.cov_a[g], splats.cov_b[g], vm, cam, frustum_limits(cam))
    det = q[0] * q[2] - q[1] * q[1]
    o = splats.opacities[g]
    if det <= 0.0:  # (as `project_one` culls it)
        det = 1.0
        o = 0.0
    r2 = splats.r2[g]
    colour = sh_colour(splats.sh, g, splats.sh_degree, wp.normalize(mu - camera_centre(vm)))
    return RecordShared(
        cam.fx * t[0] * inv_z + cam.cx, cam.fy * t[1] * inv_z + cam.cy, wp.sqrt(r2 * q[0]), wp.sqrt(r2 * q[2]),
        q[2] / det, -q[1] / det, q[0] / det, o,
        colour[0], colour[1], colour[2], t[2],
    )


@wp.func
def gaussian_row_packed(splats: Splats, g: int, viewmats: wp.array(dtype=wp.mat44), v: int, cam: Optics) -> RecordShared:
    """`gaussian_row` from Gaussian g's packed row (`gaussian_rows`): three float4 loads in place of six arrays'
    fields (fourteen scalar loads from six cache lines), and at SH degree 0 the row's colour (the same floats
    `sh_colour` gives) instead of the view direction and its sum. (It repeats gaussian_row's projection lines:
    sharing them through one function, tried, loads the covariance before the camera point and the GPU's
    80-register gather build then spills 24-72 bytes. Kept as a variant until a GPU times it.)"""
    vm = viewmats[v]
    a = splats.rows[g, 0]
    b = splats.rows[g, 1]
    c = splats.rows[g, 2]
    mu = wp.vec3(a[0], a[1], a[2])
    t = camera_point(mu, vm)
    inv_z = 1.0 / t[2]
    q = screen_covariance(t, inv_z, wp.vec3(b[0], b[1], b[2]), wp.vec3(c[0], c[1], c[2]), vm, cam, frustum_limits(cam))
    det = q[0] * q[2] - q[1] * q[1]
    o = a[3]
    if det <= 0.0:  # (as `project_one` culls it)
        det = 1.0
        o = 0.0
    r2 = b[3]
    colour = wp.vec3(0.0)
    if splats.sh_degree == 0:
        d = splats.rows[g, 3]
        colour = wp.vec3(d[0], d[1], d[2])
    else:
        colour = sh_colour(splats.sh, g, splats.sh_degree, wp.normalize(mu - camera_centre(vm)))
    return RecordShared(
        cam.fx * t[0] * inv_z + cam.cx, cam.fy * t[1] * inv_z + cam.cy, wp.sqrt(r2 * q[0]), wp.sqrt(r2 * q[2]),
        q[2] / det, -q[1] / det, q[0] / det, o,
        colour[0], colour[1], colour[2], t[2],
    )


@wp.func
def box_misses_rows(mx: float, my: float, ex: float, ey: float, x0: float, x1: float, y0: float, y1: float) -> bool:
    """Whether a support box (centre (mx, my), half widths (ex, ey) pixels, widened by 1 % + 0.1 px against rounding
    in the conic) misses every pixel centre of [x0, x1] x [y0, y1]: no pixel there can have alpha > 0."""
    gx = cull_reach(ex)
    gy = cull_reach(ey)
    return mx + gx < x0 or mx - gx > x1 or my + gy < y0 or my - gy > y1


@wp.func
def reach_bits(mx: float, my: float, ex: float, ey: float, k: int, x0: float, x1: float, y0: float, y1: float, y0b: float, y1b: float) -> wp.uint64:
    """Bit k (record k of a batch may reach a pixel centre of rows y0..y1) | bit 32 + k (of rows y0b..y1b), both
    over the columns x0..x1: `box_misses_rows` negated, as the shared compositor's record masks."""
    bits = wp.uint64(0)
    if not box_misses_rows(mx, my, ex, ey, x0, x1, y0, y1):
        bits = wp.uint64(1) << wp.uint64(k)
    if not box_misses_rows(mx, my, ex, ey, x0, x1, y0b, y1b):
        bits = bits | (wp.uint64(1) << wp.uint64(32 + k))
    return bits


@wp.func
def span_bits(centre: float, reach: float, first: int, side: int) -> int:
    """Bits t (0 <= t < side) of the pixels first + t whose centres first + t + 1/2 lie in [centre - reach,
    centre + reach] (to float rounding, which the box's margin covers)."""
    t0 = int(wp.clamp(wp.ceil(centre - reach - 0.5) - float(first), 0.0, float(side)))  # (clamped as floats: a far
    t1 = int(wp.clamp(wp.floor(centre + reach - 0.5) - float(first), -1.0, float(side - 1)))  # centre fits no int)
    if t0 > t1:
        return 0
    return ((1 << (t1 + 1)) - 1) ^ ((1 << t0) - 1)


@wp.func
def box_cover_word(mx: float, my: float, ex: float, ey: float, left: int, top: int, side: int) -> int:
    """Bit r (r < side) where the support box (`box_misses_rows`' widened box) reaches the centres of the tile's row
    top + r, bit 8 + c where it reaches those of column left + c: the box holds pixel (c, r)'s centre where both
    bits are set (the box is separable), for tiles of at most 8x8."""
    return span_bits(my, cull_reach(ey), top, side) | (span_bits(mx, cull_reach(ex), left, side) << 8)


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __int_as_float(w);
#else
float f;
memcpy(&f, &w, sizeof(f));
return f;
#endif
""")
def int_bits_as_float(w: int) -> float:
    """The float whose 32 bits are w's (a reinterpretation, no conversion)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __float_as_int(f);
#else
int w;
memcpy(&w, &f, sizeof(w));
return w;
#endif
""")
def float_bits_as_int(f: float) -> int:
    """The int whose 32 bits are f's: `int_bits_as_float` undone."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __ffs(static_cast<int>(m)) - 1;
#else
return __builtin_ctz(m);
#endif
""")
def lowest_set_bit(m: wp.uint32) -> int:
    """The index of the lowest set bit of m (m != 0): CUDA's __ffs - 1, a CPU's count of trailing zeros."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __ffsll(static_cast<long long>(m)) - 1;
#else
return __builtin_ctzll(m);
#endif
""")
def lowest_set_bit64(m: wp.uint64) -> int:
    """`lowest_set_bit` of a 64-bit m (m != 0)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __popcll(m);
#else
return __builtin_popcountll(m);
#endif
""")
def bit_count64(m: wp.uint64) -> int:
    """How many bits of m are set."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 800
return static_cast<int>(__reduce_max_sync(__activemask(), static_cast<unsigned int>(c)));
#else
return c;
#endif
""")
def warp_max(c: int) -> int:
    """The largest c (>= 0) over the converged lanes of the calling thread's warp (CUDA, sm_80 and later: one
    redux.sync); a CPU thread's, or an older GPU's, own c. A loop run this many times by every lane of a warp,
    each lane masking the runs past its own c, does what each lane's own c runs would, with the lanes in step."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
const unsigned int lanes = min(32u, blockDim.x - (threadIdx.x & ~31u));
return static_cast<int>(__ballot_sync(lanes >= 32u ? 0xffffffffu : (1u << lanes) - 1u, p != 0));
#else
return p != 0 ? 1 : 0;
#endif
""")
def warp_ballot(p: int) -> int:
    """Bit l set where p != 0 on lane l of the calling thread's warp (CUDA: one vote.ballot over every lane the
    block gives the warp, which waits for them all: call it where every one of them does); a CPU thread is a
    warp of one lane (bit 0: its own p)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return true;
#else
return false;
#endif
""")
def cuda_build() -> bool:
    """True in a CUDA build, false in a CPU one (with or without cooperative blocks): a compile-time branch for
    warp-level code the CPU has no equivalent of (the compiler drops the other side)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __syncthreads_and(p != 0) != 0;
#else
return p != 0;
#endif
""")
def block_all(p: int) -> bool:
    """Whether p != 0 on every thread of the block (CUDA: one barrier that ANDs, bar.red.and; every thread of the
    block must call it); a CPU thread's own p (CPU builds use a block sum instead: `block_done`)."""
    ...


@wp.func
def block_done(done: int) -> bool:
    """Whether done != 0 on every thread of the block: on CUDA `block_all` (one barrier), on a CPU a block sum
    (a thread alone, or Warp's cooperative CPU blocks). A barrier either way: every thread of the block calls it."""
    if cuda_build():
        return block_all(done)
    return wp.tile_sum(wp.tile(done))[0] == wp.block_dim()


@wp.func
def cover_ballots(cover: int, lane: int) -> int:
    """CUDA, every lane of a warp converged: lane t of the warp (t < 16) gets the ballot of bit t of the warp's
    cover words (`box_cover_word`, one a lane, each lane's record): bit k of lane r's word (r < 8) is set where
    record k reaches the tile's row r, of lane 8 + c's where it reaches column c. Sixteen votes a batch in place
    of each lane testing every record of the batch (`composite_shared(pixel_masks=True)`)."""
    word = int(0)
    own = lane & 31
    for t in range(16):
        b = warp_ballot((cover >> t) & 1)
        if t == own:
            word = b
    return word


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return false;
#else
return dim == 1;
#endif
""")
def thread_alone(dim: int) -> bool:
    """Whether a thread is its own block (`dim`: wp.block_dim()): a CPU launch without cooperative blocks; false
    in a CUDA build, where the compiler then drops the single-thread path."""
    ...


def composite_shared(
    pixels: int, max_registers: int | None = None, fast_math: bool = False, lane_pixels: int = 1, record_masks: bool = False,
    pixel_masks: bool | None = None, gather: bool = False, unroll: int = 1, packed: bool = False, prefetch: bool = False,
):
    """The per-pixel blending of `composite_pixels` with the tile's list read in batches gathered into shared
    memory by the whole block, a block of `threads = ceil(pixels / lane_pixels)` lanes (pixels: the tile's
    pixel count, a compile-time constant) and a batch of as many records, lane k loading record k; a block
    stops when all its pixels are done (on CUDA one barrier that ANDs their done flags, `block_all`, ends each
    batch: 64 registers instead of 72 for the default 8x8 build, sm_90, against a block sum's shuffles).
    Launch with `wp.launch(dim=(tiles, kernel.shared_threads), block_dim=kernel.shared_threads)` (not
    launch_tiled, whose CPU block width 1 would drop the pixel index).
    On a CPU (block width 1) each thread gathers the batches itself: the same sums in the same order.

    lane_pixels 2: lane l blends pixels l and l + threads (on 8x8 tiles one warp, the tile's rows 0-3 and
    4-7), two independent chains a lane for each record it reads from shared memory once; its cull tests
    the record against each half's rows (each test the same for the whole warp). Each pixel's sums are
    those of lane_pixels 1, bit for bit.

    record_masks (one-warp blocks: lane_pixels 2 on tiles of at most 8x8, or 1 on at most 5x5):
    the cull as two 32-bit masks a batch instead of a test a record: each lane tests the record it gathers
    against the rows of the tile's first pixels (bit k) and of its second (bit 32 + k), two warp votes gather
    them (a CUDA build; on a CPU one block sum ORs the distinct bits), and the blend loop visits only the set
    bits (lowest first: depth order), so a record that reaches neither costs nothing. The same records blended
    in the same order: the image bit for bit.

    pixel_masks (one pixel a lane, tiles of at most 8x8: batches of at most 64 records; None, the
    default: on wherever those hold, so on the GPU's 8x8 tiles; H100, 512 views of the test field at 64x48: the
    compositor 4.48 ms against the warp cull's 7.54, BENCHMARKS.md's seventeenth session): the lane
    that gathers a record also writes, in place of its extent x, which rows and columns of the tile its widened
    box reaches (`box_cover_word`: the cull's test, separable; the word's bits stored as the float's); each lane's
    64-bit mask over the batch is then, in a CUDA build, the AND of its row's and its column's votes (each warp
    casts sixteen ballots over its lanes' words, `cover_ballots`, stored in place of the extent y: four shared
    loads a lane, in place of the CPU's loop, in which a lane tests every record: a shared load, an and and a
    compare a record; 64 registers, 32 warps an SM, as that loop's build), and it blends only its set
    bits, lowest (nearest) first, its warp's lanes in step for the warp's largest count (`warp_max`), each lane
    masking the runs past its own. On the headline views that is 2.2x fewer warp loop iterations than the warp
    cull's (`python tools/cull_stats.py --loops`: 169,900 against 369,597 over 300 sampled tiles). A skipped
    record has alpha 0 at the pixel, so the image is the same bit for bit.

    The batch is a (batch, 12) shared tile, a record's fields in one 48-byte row (`shared_row`), read with
    the cut-offs as selects (`splat_alpha_select`): the compiled loop reads a record with three 4-float
    vector loads (sm_90 PTX). Without pixel or record masks (the warp cull), each lane first tests the record's support box
    against the pixel rows of its warp (lanes 32w .. 32w + 31: the same rows for the whole warp, so the branch
    does not diverge) and the warp skips a record that reaches none of them: on 32 of the test field's
    headline views at 64x48 with 8x8 tiles, 42 % of the (record, warp) pairs a tile walks (44 % with no margin,
    24 % with 1 px; `python tools/cull_stats.py`), for one vector load and a few compares. A skipped
    record has alpha 0 at every pixel of those rows (the margin covers the conic's rounding), so the image is
    the same bit for bit. (The tenth session's layout, a field's batch a row, ten scalar loads a record and
    no cull, and the records build without the cull or with its update in a branch were options until the
    twentieth session; none can hold the lane masks or the gather, whose 8x8 build blends 512 headline views
    in 4.38 ms on an H100 against the fields layout's 6.7 on an H200: BENCHMARKS.md.)

    A pixel whose T would fall below 1e-4 stays in the batch's loop with its updates masked by selects
    rather than leaving it: a divergent `break` there made the compiled loop run a warp's lanes almost one
    at a time (H200, Nsight Compute: 3.6 of 32 lanes active an instruction; 512 views of the test field
    blended in 18.5 ms against 6.7 masked, tools/register_sweep.py, BENCHMARKS.md).
    max_registers: a CUDA register budget per thread (`__maxnreg__`; None: the compiler's choice), which
    trades spills for resident blocks (tools/register_sweep.py measures it). fast_math: build with Warp's
    fast_math (on CUDA `--use_fast_math`: exp as ex2.approx, not the exact expf's dozen instructions; the image
    then differs from the other compositors' in the last bits; the sweep's variant `F`).

    gather (the renderer's GPU build, `render.GPU_SHARED_BUILD`): the list's values are Gaussians, not records, and the
    lane that gathers one projects it into the tile's view itself (`gaussian_row`: the row `shared_row` reads
    from the record `write_splats` would have written). The binning then writes only keys (`write_splats`
    with gather 1): 12 scattered floats and an SH colour less a (view, Gaussian) pair, no record buffer (1.28 GB
    for 512 views of the test field at 64x48), and the gather reads the Gaussians (about 13 MB for the test
    field's 215,670, within a GPU's L2) instead of a record buffer that is not; it pays a projection a
    gathered pair, and only for the pairs a tile reaches before its pixels are done. H100, 512 views of the test
    field at 64x48 (tools/register_sweep.py, BENCHMARKS.md's eighteenth session): write_splats 3.51 -> 1.78 ms,
    the compositor 4.51 -> 4.38 with 80 registers (4.66 with the compiler's 96), the render 12.86 -> 10.96 ms.
    On a CPU without cooperative blocks each thread gathers (so projects) the whole batch itself: there it
    is slower, and the renderer reads records.
    The kernel's `splats`, `viewmats` and `cam` arguments are read only in this build; `records` only in the
    others.

    unroll 2 (pixel_masks builds): each turn of the blend loop takes a lane's next two set bits, their two
    alphas computed before either is blended (two independent exps in flight), then blends them in order:
    half the loop's turns (ceil of the warp's largest count / 2) for two Gaussians' fields held at once. The
    same records in the same order with the same arithmetic: the image bit for bit (the sweep's variant `D`).

    packed (with gather): the gathering lane reads its Gaussian's packed row (`gaussian_row_packed`, the
    Splats' `rows`: three float4 loads, and at SH degree 0 the colour itself) instead of the six arrays
    `gaussian_row` reads; the same floats, so the image bit for bit (the sweep's variant `K`).

    prefetch: each lane loads its list entry (the sort's value: a Gaussian or a record index) of the next batch
    right after the current batch is in shared memory, so that load's latency passes while the batch blends
    and the next gather starts from the index (one dependent global load less at each batch's start: the
    gather is latency-bound, its 8x8 block two warps). The same entries: the image bit for bit (the sweep's
    variant `Q`)."""
    gather = bool(gather)
    if lane_pixels not in (1, 2):
        raise ValueError(f"composite_shared: lane_pixels must be 1 or 2, got {lane_pixels!r}")
    two = lane_pixels == 2
    masks = bool(record_masks)
    if masks and -(-pixels // lane_pixels) > 32:
        raise ValueError(f"composite_shared: record_masks needs blocks of at most 32 threads (one warp), got {pixels} pixels, lane_pixels {lane_pixels}")
    if pixel_masks is None:  # the default wherever it builds: tiles up to 8x8, a pixel a lane
        pixel_masks = not two and not masks and pixels <= 64
    own = bool(pixel_masks)
    if own and (two or masks or pixels > 64):
        raise ValueError("composite_shared: pixel_masks needs one pixel a lane, no record_masks and tiles of at most 64 pixels, "
                         f"got {pixels} pixels, lane_pixels {lane_pixels}, record_masks {masks}")
    # the votes (`cover_ballots`) need 16 lanes in every warp of the block for the 16 words: not 6x6 tiles (a
    # warp of 4), which count with the loop on CUDA too
    own_votes = own and (pixels % 32 == 0 or pixels % 32 >= 16)
    if unroll not in (1, 2) or (unroll == 2 and not own):
        raise ValueError(f"composite_shared: unroll must be 1, or 2 with pixel_masks, got {unroll!r} (pixel_masks {own})")
    pair_turns = unroll == 2
    packed = bool(packed)
    if packed and not gather:
        raise ValueError("composite_shared: packed needs gather (it is how a gathering lane reads its Gaussian)")
    prefetch = bool(prefetch)
    key = (pixels, max_registers, fast_math, lane_pixels, masks, own, gather, pair_turns, packed, prefetch)
    if key in _SHARED_KERNELS:
        return _SHARED_KERNELS[key]
    side = math.isqrt(pixels)
    if side * side != pixels:
        raise ValueError(f"composite_shared: pixels must be a tile's pixel count (a square), got {pixels}")
    batch = -(-pixels // lane_pixels)  # the block's threads, and the records a batch
    TILE_SIDE = wp.constant(side)
    PIXELS = wp.constant(pixels)
    THREADS = wp.constant(batch)
    LAST_COLUMN = wp.constant(float(side - 1))

    def last_warp_row(first_aligned: bool) -> float:
        """Rows past its first that 32 consecutive pixel indices span: 32 / side - 1 where side divides 32 and
        the first index, else at most 31 // side + 1 (never more than the tile's side - 1)."""
        return float(min(side - 1, 32 // side - 1 if 32 % side == 0 and first_aligned else 31 // side + 1))

    LAST_WARP_ROW = wp.constant(last_warp_row(True))  # a warp's first pixels start at 32 w
    LAST_WARP_ROW_B = wp.constant(last_warp_row(batch % side == 0))  # its second ones at threads + 32 w

    def kernel(
        values: wp.array(dtype=int),
        tile_start: wp.array(dtype=int),
        tile_end: wp.array(dtype=int),
        records: wp.array2d(dtype=float),
        splats: Splats,
        viewmats: wp.array(dtype=wp.mat44),
        cam: Optics,
        tiles_x: int,
        tiles_per_view: int,
        tile_size: int,
        background: wp.vec3,
        rgb: wp.array4d(dtype=float),
        alpha_out: wp.array3d(dtype=float),
        depth_out: wp.array3d(dtype=float),
    ):
        tile, lane = wp.tid()
        pix = tile_pixel(tile, lane, tiles_x, tiles_per_view, tile_size)
        v = pix[0]
        i = pix[1]
        j = pix[2]
        inside = in_image(pix, alpha_out)
        px = float(j) + 0.5
        py = float(i) + 0.5
        # the pixel centres of this lane's warp: x0 .. x0 + LAST_COLUMN, y0 .. y0 + LAST_WARP_ROW (the tile's
        # columns, the rows its 32 lanes cover; TILE_SIDE = sqrt(pixels) = tile_size, a constant of this build)
        top = i - lane // TILE_SIDE  # the tile's first row
        tile_left = j - lane % TILE_SIDE  # and column
        cover_sel = (1 << (lane // TILE_SIDE)) | (1 << (8 + lane % TILE_SIDE))  # pixel_masks: this pixel's row and column bits
        x0 = float(tile_left) + 0.5
        y0 = float(top + ((lane // 32) * 32) // TILE_SIDE) + 0.5
        trans = float(1.0)
        col = wp.vec3(0.0)
        dep = float(0.0)
        done = int(1)
        if inside:
            done = 0
        # lane_pixels 2: the lane's second pixel, index lane + THREADS of the tile (done from the start where
        # there is none), and its warp's rows y0b .. y0b + LAST_WARP_ROW_B
        trans_b = float(1.0)
        col_b = wp.vec3(0.0)
        dep_b = float(0.0)
        done_b = int(1)
        pix_b = wp.vec3i(0)
        inside_b = False
        y0b = float(0.0)
        if wp.static(two):
            if lane + THREADS < PIXELS:
                pix_b = tile_pixel(tile, lane + THREADS, tiles_x, tiles_per_view, tile_size)
                inside_b = in_image(pix_b, alpha_out)
            y0b = float(top + (THREADS + (lane // 32) * 32) // TILE_SIDE) + 0.5
            if inside_b:
                done_b = 0
        pxb = float(pix_b[2]) + 0.5
        pyb = float(pix_b[1]) + 0.5
        start = tile_start[tile]
        end = tile_end[tile]
        rec = wp.tile_zeros(shape=(batch, REC_SHARED), dtype=float, storage="shared")  # (k, field)
        ahead = int(0)  # prefetch: this lane's entry of the batch to gather next
        if wp.static(prefetch):
            if lane < end - start:
                ahead = values[start + lane]
        for b in range((end - start + batch - 1) // batch):
            s = start + b * batch
            n = wp.min(batch, end - s)
            bits = wp.uint64(0)  # record_masks: bit k / 32 + k, record k may reach the first / second pixels' rows
            if thread_alone(wp.block_dim()):  # a CPU thread is its own block: it gathers the whole batch
                for k in range(n):
                    r = values[s + k]
                    row = RecordShared()
                    if wp.static(packed):
                        row = gaussian_row_packed(splats, r, viewmats, v, cam)
                    elif wp.static(gather):
                        row = gaussian_row(splats, r, viewmats, v, cam)
                    else:
                        row = shared_row(records, r)
                    for f in range(REC_SHARED):
                        rec[k, f] = row[f]
                    if wp.static(own):  # the box as rows and columns of the tile, in place of the extent x
                        rec[k, 2] = int_bits_as_float(box_cover_word(row[0], row[1], row[2], row[3], tile_left, top, TILE_SIDE))
                    if wp.static(masks):
                        bits = bits | reach_bits(row[0], row[1], row[2], row[3], k, x0, x0 + LAST_COLUMN, y0, y0 + LAST_WARP_ROW, y0b, y0b + LAST_WARP_ROW_B)
            else:  # lane k gathers record k of the batch
                mine = RecordShared()
                if lane < n:
                    entry = int(0)
                    if wp.static(prefetch):
                        entry = ahead
                    else:
                        entry = values[s + lane]
                    if wp.static(packed):
                        mine = gaussian_row_packed(splats, entry, viewmats, v, cam)
                    elif wp.static(gather):
                        mine = gaussian_row(splats, entry, viewmats, v, cam)
                    else:
                        mine = shared_row(records, entry)
                    if wp.static(own):  # (its bits in the float's: no conversion either way)
                        mine[2] = int_bits_as_float(box_cover_word(mine[0], mine[1], mine[2], mine[3], tile_left, top, TILE_SIDE))
                    if wp.static(masks):
                        bits = reach_bits(mine[0], mine[1], mine[2], mine[3], lane, x0, x0 + LAST_COLUMN, y0, y0 + LAST_WARP_ROW, y0b, y0b + LAST_WARP_ROW_B)
                if wp.static(own_votes):
                    if cuda_build():  # the warp's row and column votes, in place of the extent y (lanes past n: no bits)
                        mine[3] = int_bits_as_float(cover_ballots(float_bits_as_int(mine[2]), lane))
                wp.tile_assign(wp.tile_transpose(rec), wp.tile(mine))  # (synchronises the block)
                if wp.static(prefetch):  # the next batch's entry, in flight while this batch blends
                    if lane < end - s - batch:
                        ahead = values[s + batch + lane]
                if wp.static(masks):
                    if cuda_build():  # the warp's two votes: lane k's bits k and 32 + k
                        first = wp.uint32(warp_ballot(int((bits >> wp.uint64(lane)) & wp.uint64(1))))
                        second = wp.uint32(warp_ballot(int((bits >> wp.uint64(32 + lane)) & wp.uint64(1))))
                        bits = (wp.uint64(second) << wp.uint64(32)) | wp.uint64(first)
                    else:
                        bits = wp.tile_sum(wp.tile(bits))[0]  # distinct bits: their sum is their OR
            if wp.static(masks):  # only the records that reach a live half's rows, lowest bit (nearest) first
                mask_a = wp.uint32(bits & wp.uint64(0xFFFFFFFF))
                mask_b = wp.uint32(0)
                if wp.static(two):
                    mask_b = wp.uint32(bits >> wp.uint64(32))
                left = mask_a | mask_b
                while left != wp.uint32(0):  # the same for the whole block (no divergent exit: see above)
                    k = lowest_set_bit(left)
                    bit = left & (wp.uint32(0) - left)  # the lowest set bit alone
                    left = left ^ bit
                    skip = done != 0 or (mask_a & bit) == wp.uint32(0)
                    skip_b = done_b != 0 or (mask_b & bit) == wp.uint32(0)  # (always in the one-pixel build: done_b 1)
                    col, dep, trans, done, col_b, dep_b, trans_b, done_b = blend_shared_pair(
                        rec, k, skip, skip_b, px, py, pxb, pyb, col, dep, trans, done, col_b, dep_b, trans_b, done_b)
            elif wp.static(own):  # the lane's own mask over the batch, its set bits blended in depth order
                mine_bits = wp.uint64(0)
                if done == 0:  # (as two 32-bit halves: half the 64-bit shifts and ors)
                    low = wp.uint32(0)
                    high = wp.uint32(0)
                    voted = False
                    if wp.static(own_votes):
                        voted = cuda_build()
                    if voted:  # the votes of the pixel's row and column: warp 0's records, then warp 1's
                        row_word = lane // TILE_SIDE
                        column_word = 8 + lane % TILE_SIDE
                        low = wp.uint32(float_bits_as_int(rec[row_word, 3]) & float_bits_as_int(rec[column_word, 3]))
                        if n > 32:
                            high = wp.uint32(float_bits_as_int(rec[32 + row_word, 3]) & float_bits_as_int(rec[32 + column_word, 3]))
                    else:  # a CPU: the lane tests every record of the batch
                        for k in range(wp.min(n, 32)):
                            if (float_bits_as_int(rec[k, 2]) & cover_sel) == cover_sel:  # the box holds this lane's pixel centre
                                low = low | (wp.uint32(1) << wp.uint32(k))
                        for k in range(32, n):
                            if (float_bits_as_int(rec[k, 2]) & cover_sel) == cover_sel:
                                high = high | (wp.uint32(1) << wp.uint32(k - 32))
                    mine_bits = (wp.uint64(high) << wp.uint64(32)) | wp.uint64(low)
                if wp.static(pair_turns):  # two set bits a turn, both alphas before either blend
                    for _run in range((warp_max(bit_count64(mine_bits)) + 1) // 2):  # (every lane of the warp converged here)
                        skip = mine_bits == wp.uint64(0) or done != 0
                        k = int(0)
                        if not skip:
                            k = lowest_set_bit64(mine_bits)
                            mine_bits = mine_bits & (mine_bits - wp.uint64(1))
                        skip2 = mine_bits == wp.uint64(0) or done != 0  # (a done the first blend sets: masked_blend adds nothing)
                        k2 = int(0)
                        if not skip2:
                            k2 = lowest_set_bit64(mine_bits)
                            mine_bits = mine_bits & (mine_bits - wp.uint64(1))
                        alpha = splat_alpha_select(rec[k, 0], rec[k, 1], rec[k, 4], rec[k, 5], rec[k, 6], rec[k, 7], px, py)
                        alpha2 = splat_alpha_select(rec[k2, 0], rec[k2, 1], rec[k2, 4], rec[k2, 5], rec[k2, 6], rec[k2, 7], px, py)
                        if skip:
                            alpha = 0.0
                        if skip2:
                            alpha2 = 0.0
                        col, dep, trans, done = masked_blend(alpha, wp.vec3(rec[k, 8], rec[k, 9], rec[k, 10]), rec[k, 11], col, dep, trans, done)
                        col, dep, trans, done = masked_blend(alpha2, wp.vec3(rec[k2, 8], rec[k2, 9], rec[k2, 10]), rec[k2, 11], col, dep, trans, done)
                else:
                    for _run in range(warp_max(bit_count64(mine_bits))):  # (every lane of the warp converged here)
                        skip = mine_bits == wp.uint64(0) or done != 0
                        k = int(0)
                        if not skip:
                            k = lowest_set_bit64(mine_bits)
                            mine_bits = mine_bits & (mine_bits - wp.uint64(1))
                        alpha = splat_alpha_select(rec[k, 0], rec[k, 1], rec[k, 4], rec[k, 5], rec[k, 6], rec[k, 7], px, py)
                        if skip:
                            alpha = 0.0
                        col, dep, trans, done = masked_blend(alpha, wp.vec3(rec[k, 8], rec[k, 9], rec[k, 10]), rec[k, 11], col, dep, trans, done)
            elif done == 0 or done_b == 0:
                for k in range(n):
                    if wp.static(two):  # both pixels from one read of the record
                        mx = rec[k, 0]
                        my = rec[k, 1]
                        skip = box_misses_rows(mx, my, rec[k, 2], rec[k, 3], x0, x0 + LAST_COLUMN, y0, y0 + LAST_WARP_ROW) or done != 0
                        skip_b = box_misses_rows(mx, my, rec[k, 2], rec[k, 3], x0, x0 + LAST_COLUMN, y0b, y0b + LAST_WARP_ROW_B) or done_b != 0
                        col, dep, trans, done, col_b, dep_b, trans_b, done_b = blend_shared_pair(
                            rec, k, skip, skip_b, px, py, pxb, pyb, col, dep, trans, done, col_b, dep_b, trans_b, done_b)
                    else:  # the warp cull (a done lane skips too: a warp done mid-batch stops blending at once)
                        mx = rec[k, 0]
                        my = rec[k, 1]
                        if not (box_misses_rows(mx, my, rec[k, 2], rec[k, 3], x0, x0 + LAST_COLUMN, y0, y0 + LAST_WARP_ROW) or done != 0):
                            alpha = splat_alpha_select(mx, my, rec[k, 4], rec[k, 5], rec[k, 6], rec[k, 7], px, py)
                            col, dep, trans, done = masked_blend(alpha, wp.vec3(rec[k, 8], rec[k, 9], rec[k, 10]), rec[k, 11], col, dep, trans, done)
            if block_done(wp.min(done, done_b)):  # (the block's barrier before the next batch's gather)
                break
        if inside:
            finish_pixel(v, i, j, col, dep, trans, background, rgb, alpha_out, depth_out)
        if wp.static(two):
            if inside_b:
                finish_pixel(pix_b[0], pix_b[1], pix_b[2], col_b, dep_b, trans_b, background, rgb, alpha_out, depth_out)

    suffix = (f"_r{max_registers}" if max_registers else "") + ("_fast" if fast_math else "") + ("_x2" if two else "") + ("_masks" if masks else "")
    suffix += ("_own" if own else "") + ("_gather" if gather else "") + ("_pairs" if pair_turns else "") + ("_packed" if packed else "")
    suffix += "_ahead" if prefetch else ""
    kernel.__name__ = kernel.__qualname__ = f"composite_shared_{pixels}" + suffix
    # wp.tile(mine) holds one record a thread, so the module is built for blocks of `batch` threads
    options = {"block_dim": batch, "fast_math": fast_math}
    built = wp.kernel(kernel, module="unique", module_options=options, cuda_max_registers=max_registers)
    built.shared_threads = batch  # the launch's threads a tile (its block)
    built.gathers = gather  # its list's values are Gaussians (projected here), not records
    built.packed = packed  # it reads the Splats' packed rows (`gaussian_rows`), which the renderer then builds
    _SHARED_KERNELS[key] = built
    return built


@wp.kernel
def composite_tiles(
    values: wp.array(dtype=int),
    tile_start: wp.array(dtype=int),
    tile_end: wp.array(dtype=int),
    records: wp.array2d(dtype=float),
    tiles_x: int,
    tiles_per_view: int,
    tile_size: int,
    background: wp.vec3,
    rgb: wp.array4d(dtype=float),
    alpha_out: wp.array3d(dtype=float),
    depth_out: wp.array3d(dtype=float),
):
    """The same blending as `composite_pixels`, one thread per tile (v, ty, tx), splat-major (for CPUs).

    Each depth-sorted record visits only the tile pixels inside its support's
    bounding box, so a pixel's sum runs over the same records in the same order
    as in `composite_pixels` (those outside the box fail its support test there).
    While running, alpha_out holds each pixel's transmittance T (negated once
    the pixel is finished) and depth_out the weighted depth sum.
    """
    v, ty, tx = wp.tid()
    h = alpha_out.shape[1]
    w = alpha_out.shape[2]
    i0 = ty * tile_size
    j0 = tx * tile_size
    i1 = wp.min(i0 + tile_size, h) - 1
    j1 = wp.min(j0 + tile_size, w) - 1
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            alpha_out[v, i, j] = 1.0
            depth_out[v, i, j] = 0.0
            rgb[v, i, j, 0] = 0.0
            rgb[v, i, j, 1] = 0.0
            rgb[v, i, j, 2] = 0.0
    remaining = (i1 - i0 + 1) * (j1 - j0 + 1)
    tile = v * tiles_per_view + ty * tiles_x + tx
    for k in range(tile_start[tile], tile_end[tile]):
        p = values[k]
        mx = records[0, p]
        my = records[1, p]
        qa = records[2, p]
        qb = records[3, p]
        qc = records[4, p]
        o = records[5, p]
        c = wp.vec3(records[6, p], records[7, p], records[8, p])
        z = records[9, p]
        ex = records[10, p]
        ey = records[11, p]
        box = support_box(mx, my, ex, ey, i0, i1, j0, j1)  # the pixels of this tile it can reach
        for i in range(box[0], box[1] + 1):
            for j in range(box[2], box[3] + 1):
                trans = alpha_out[v, i, j]
                if trans < 0.0:
                    continue
                alpha = splat_alpha(mx, my, qa, qb, qc, o, float(j) + 0.5, float(i) + 0.5)
                if alpha == 0.0:
                    continue
                next_trans = trans * (1.0 - alpha)
                if next_trans < 0.0001:
                    alpha_out[v, i, j] = -trans
                    remaining -= 1
                    continue
                weight = alpha * trans
                rgb[v, i, j, 0] = rgb[v, i, j, 0] + weight * c[0]
                rgb[v, i, j, 1] = rgb[v, i, j, 1] + weight * c[1]
                rgb[v, i, j, 2] = rgb[v, i, j, 2] + weight * c[2]
                depth_out[v, i, j] = depth_out[v, i, j] + weight * z
                alpha_out[v, i, j] = next_trans
        if remaining == 0:
            break
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            col = wp.vec3(rgb[v, i, j, 0], rgb[v, i, j, 1], rgb[v, i, j, 2])
            finish_pixel(v, i, j, col, depth_out[v, i, j], wp.abs(alpha_out[v, i, j]), background, rgb, alpha_out, depth_out)


STAGED_KEYS = wp.constant(2048)  # the most keys a block of `write_splats_staged` gathers in shared memory (16 KB of uint32 keys and values)


@wp.kernel
def write_splats_staged(
    s: Splats,
    viewmats: wp.array(dtype=wp.mat44),
    cam: Optics,
    tiles_x: int,
    tiles_per_view: int,
    drawn: wp.array(dtype=int),
    drawn_ends: wp.array(dtype=int),
    counts: wp.array(dtype=wp.vec2i),
    shown_members: wp.array(dtype=int),
    ends: wp.array(dtype=wp.vec2i),
    record_limit: int,
    key_limit: int,
    depth_bits: int,
    gather: int,
    records: wp.array2d(dtype=float),
    keys: wp.array(dtype=Any),
    values: wp.array(dtype=int),
):
    """`write_splats` with its key stores coalesced (records, where gather is 0, are written as there): a block's
    drawn pairs are consecutive, so their keys fill one slot range [lo, hi) (the scan's), and where that holds
    at most STAGED_KEYS the block's threads put their keys in shared memory at slot - lo, then
    the block writes the range out together, consecutive threads to consecutive slots (a thread's own keys are
    otherwise consecutive slots, each store of a warp 32 scattered ones). A wider range is written as
    write_splats writes it. The same keys in the same slots. Launch over the drawn pairs rounded up to whole blocks
    (every thread of a block reaches its barrier)."""
    j = wp.tid()
    width = wp.block_dim()
    lane = j % width
    num_drawn = drawn_ends[drawn_ends.shape[0] - 1]
    j0 = j - lane  # the block's first pair
    lo = int(0)
    hi = int(0)
    if j0 < num_drawn:
        last = wp.min(j0 + width, num_drawn) - 1
        lo = ends[j0][1] - counts[j0][1]
        hi = wp.min(ends[last][1], key_limit)
    staged = hi - lo <= STAGED_KEYS
    staged_keys = wp.tile_zeros(shape=STAGED_KEYS, dtype=keys.dtype, storage="shared")
    staged_values = wp.tile_zeros(shape=STAGED_KEYS, dtype=int, storage="shared")
    if j < num_drawn:
        write_pair(s, viewmats, cam, tiles_x, tiles_per_view, j, drawn, counts, shown_members, ends, record_limit, key_limit, depth_bits, gather,
                   records, keys, values, staged_keys, staged_values, staged, lo)
    if block_done(1) and staged:  # (the block's barrier) then its range written out together
        for k in range(lane, hi - lo, width):
            keys[lo + k] = staged_keys[k]
            values[lo + k] = staged_values[k]


KEY_DTYPES = (wp.uint32, wp.int64)  # the sort keys' types (`sort_key`)


def key_overloads(kernel):
    """Register `kernel`'s overload for each sort-key type (its `keys` argument); returns the kernel."""
    for dtype in KEY_DTYPES:
        wp.overload(kernel, {"keys": wp.array(dtype=dtype)})
    return kernel


for _kernel in (write_splats, write_splats_staged, bin_splats_serial, pad_keys, tile_ranges):
    key_overloads(_kernel)
