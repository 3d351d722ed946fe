"""Warp kernels of the tile-based 3DGS rasteriser, batched over views: projection, binning and the sort's keys
(the blending is kernels/composite.py's).

The pipeline for V views of G Gaussians (each kernel a pure function of its
arrays; the device is the caller's choice):

1. `chunk_visibility`, dim (V, C), and `compact_drawn`: the (view, chunk) pairs that may draw anything, packed
   in order; `count_splats` over them: EWA splatting. For camera-space mean
   t = W mu + w and Jacobian J of the pinhole at t (t_x/t_z, t_y/t_z clamped to
   1.3 tan(fov/2) as in the Inria code, `frustum_limits`),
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
   atomics: the order, and so the image, is the same on every run (GPUs build with fast math by
   default, `kernel_build`, so their last bits differ from a CPU's).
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
4. Front-to-back alpha blending of each tile's run: kernels/composite.py. Records are columns of a
   (REC_FIELDS, R) array (`write_record`); a gathering shared compositor reads no records (its keys' values
   are Gaussians) and `write_splats` then writes keys only.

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

import threading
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
    thin splats' float32 alpha reaches at most 5e-4 of a half width beyond the box)."""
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
    lim: wp.vec4  # (x+, x-, y+, y-): the tangents the EWA Jacobian's direction is clamped to (render.camera.frustum_limits)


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
    """(x+, x-, y+, y-): the tangents to which the mean's direction t_x/t_z, t_y/t_z is clamped for J, computed once on
    the host (`beings_warp.render.camera.frustum_limits`), so that every kernel clamps at the same float32 values."""
    return cam.lim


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
    lim = frustum_limits(cam)  # the members' Jacobian bound, as `project_one` takes it
    lx = wp.max(lim[0], lim[1])
    ly = wp.max(lim[2], lim[3])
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
    records: wp.array2d(dtype=float), keys: wp.array(dtype=Any), values: wp.array(dtype=int), rec: int, off: int, stop: int, p: Splat2D, s: Splats,
    g: int, centre: wp.vec3, gather: int, base: int, tiles_x: int, cam: Optics, depth_bits: int,
) -> int:
    """Record `rec` of shown Gaussian g (its SH colour along mu - centre, the camera centre), and one key (`sort_key`
    of the global tile and the depth key) per tile its ellipse reaches from slot `off` on (none at or past `stop`),
    each key's value rec; returns the next free key slot. gather != 0 (a renderer whose compositor projects the
    Gaussians itself, the shared compositor): no record, each key's value g."""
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
                keys[k] = sort_key(keys, base + ty * tiles_x + tx, depth_q, depth_bits)
                values[k] = value
                k += 1
    return k


@wp.func
def write_pair(
    s: Splats, viewmats: wp.array(dtype=wp.mat44), cam: Optics, tiles_x: int, tiles_per_view: int, j: int, drawn: wp.array(dtype=int),
    counts: wp.array(dtype=wp.vec2i), shown_members: wp.array(dtype=int), ends: wp.array(dtype=wp.vec2i), record_limit: int, key_limit: int,
    depth_bits: int, gather: int, segment_views: int, drawn_ends: wp.array(dtype=int), records: wp.array2d(dtype=float), keys: wp.array(dtype=Any),
    values: wp.array(dtype=int),
):
    """`write_splats`' work for the j-th drawn pair: its shown members' records and keys at its scanned slots
    the spare tile's keys in any slots left. segment_views > 0: its keys number the tiles from its segment's
    first (views [s S, s S + S), S = segment_views) and land `segment_pair_start` slots further on, so that
    segment s's keys and its sort's scratch fill [2 a_s, 2 a_{s+1}) (a_s: the pairs of the segments before it)."""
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
        spare_tile = viewmats.shape[0] * tiles_per_view
        if segment_views > 0:
            first_view = (v // segment_views) * segment_views
            shift = segment_pair_start(drawn_ends, ends, first_view * n_chunks)
            off += shift
            stop += shift
            base = (v - first_view) * tiles_per_view
            spare_tile = segment_views * tiles_per_view  # past every tile of the segment: tile_ranges maps it to the call's spare
        centre = camera_centre(vm)  # view-dependent colour along mu - camera centre
        first = s.chunk_start[c]
        mask = shown_members[j]
        for g in range(first, s.chunk_start[c + 1]):
            masked = g - first < 32  # shown where its mask bit is set: its tiles are tested as its keys are written
            if masked and ((mask >> (g - first)) & 1) == 0:
                continue
            p = project_one(s.means[g], s.cov_a[g], s.cov_b[g], s.s_max[g], s.opacities[g], s.r2[g], vm, cam, not masked)
            if p.ntiles > 0 and rec < rec_stop:
                off = write_splat(records, keys, values, rec, off, stop, p, s, g, centre, gather, base, tiles_x, cam, depth_bits)
                rec += 1
        spare = sort_key(keys, spare_tile, wp.int64(0), depth_bits)
        while off < stop:  # only if this pass found fewer tiles than count_splats did (or records hit their limit)
            keys[off] = spare
            values[off] = 0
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
    segment_views: int,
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
    segment_views > 0: keys of segment-local tiles, each segment's keys in its own stretch (`write_pair`), sorted
    segment by segment (uint32 keys where the call's tile numbers would not fit them).
    """
    j = wp.tid()
    if j < drawn_ends[drawn_ends.shape[0] - 1]:
        write_pair(s, viewmats, cam, tiles_x, tiles_per_view, j, drawn, counts, shown_members, ends, record_limit, key_limit, depth_bits, gather,
                   segment_views, drawn_ends, records, keys, values)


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
                            write_splat(records, keys, values, int(rec), int(off), key_limit, p, s, g, centre, gather, base, tiles_x, cam, depth_bits)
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


@wp.func
def segment_pair_start(drawn_ends: wp.array(dtype=int), ends: wp.array(dtype=wp.vec2i), first_pair: int) -> int:
    """The keys of the drawn (view, chunk) pairs before index first_pair (= first view x chunks): the scanned pair
    count `ends` of the last drawn pair before it (`drawn_ends`: the drawn pairs' inclusive scan)."""
    if first_pair == 0:
        return 0
    before = drawn_ends[first_pair - 1]
    if before == 0:
        return 0
    return ends[before - 1][1]


@wp.kernel
def segment_starts(drawn_ends: wp.array(dtype=int), ends: wp.array(dtype=wp.vec2i), num_views: int, num_chunks: int, segment_views: int,
                   out: wp.array(dtype=int)):
    """out[s] = a_s, the keys of the segments before segment s (views [s S, s S + S)), for s = 0 .. ceil(V / S); the
    last entry is the call's total."""
    s = wp.tid()
    out[s] = segment_pair_start(drawn_ends, ends, wp.min(s * segment_views, num_views) * num_chunks)


@wp.kernel
def tile_ranges(
    keys: wp.array(dtype=Any),
    first: int,
    count: int,
    depth_bits: int,
    tile_base: int,
    tile_count: int,
    spare_tile: int,
    tile_start: wp.array(dtype=int),
    tile_end: wp.array(dtype=int),
):
    """[tile_start, tile_end) of each tile in the sorted keys [first, first + count) (both zeroed by the caller), as
    positions in the whole key list: a key's tile t is tile tile_base + t of the call, or the call's spare tile
    where t >= tile_count (a segment's own numbering, `write_splats`; the whole call's: 0, its tiles + 1)."""
    k = wp.tid()
    t = key_tile(keys, first + k, depth_bits)
    tile = spare_tile
    if t < tile_count:
        tile = tile_base + t
    if k == 0:
        tile_start[tile] = first
    else:
        if key_tile(keys, first + k - 1, depth_bits) != t:
            tile_start[tile] = first + k
    if k == count - 1:
        tile_end[tile] = first + count
    else:
        if key_tile(keys, first + k + 1, depth_bits) != t:
            tile_end[tile] = first + k + 1


# Packed records: REC_FIELDS floats per (view, Gaussian) kept, one row per field of a (REC_FIELDS, R) array:
# neighbouring threads of write_splats write neighbouring records, so a field's stores land together
# (a record per row was slower to write on a GPU).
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


KEY_DTYPES = (wp.uint32, wp.int64)  # the sort keys' types (`sort_key`)


def key_overloads(kernel):
    """Register `kernel`'s overload for each sort-key type (its `keys` argument); returns the kernel."""
    for dtype in KEY_DTYPES:
        wp.overload(kernel, {"keys": wp.array(dtype=dtype)})
    return kernel


for _kernel in (write_splats, bin_splats_serial, pad_keys, tile_ranges):
    key_overloads(_kernel)

_BUILDS: dict = {}
_BUILDS_LOCK = threading.Lock()  # a build made once even where CPU render threads ask for it at once


def kernel_build(kernel, max_registers: int | None = None, fast_math: bool = False):
    """`kernel` (any module's) rebuilt in a module of its own with a CUDA register budget (`__maxnreg__`; None
    keeps the kernel's own) and/or Warp's fast_math (CUDA `--use_fast_math`: division, sqrt, log and exp as the
    approximate instructions, denormals flushed; the renderer's GPU default); the kernel
    itself where neither changes it. Built once a (kernel, build); generic kernels keep their key overloads."""
    max_registers = max_registers if max_registers is not None else kernel.options.get("cuda_max_registers")
    if max_registers == kernel.options.get("cuda_max_registers") and not fast_math:
        return kernel
    key = (id(kernel), max_registers, fast_math)
    with _BUILDS_LOCK:
        if key not in _BUILDS:
            build = wp.kernel(kernel.func, cuda_max_registers=max_registers, module="unique",
                              module_options={"fast_math": True} if fast_math else None)
            if kernel.is_generic:
                key_overloads(build)
            _BUILDS[key] = (kernel, build)  # (the kernel kept alive with its id)
        return _BUILDS[key][1]
