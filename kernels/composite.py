"""Warp kernels that blend the sorted tile lists into images, batched over views.

Front-to-back alpha blending of each pixel over its tile's run (the list kernels/splat.py sorts),
    sigma = 1/2 d^T conic d,  alpha = min(0.99, o exp(-sigma)),
    C = sum_i c_i alpha_i T_i,  T_{i+1} = T_i (1 - alpha_i),
skipping alpha < 1/255 and stopping before T would fall below 1e-4 (`PUBLISHED_STOP`, the Inria code's and gsplat's;
`RenderConfig.saturate_below` = tau stops sooner, the Gaussian that takes T below tau absorbing the light left):
`composite_pixels` (one thread per pixel, a tile's pixels consecutive),
`composite_shared(pixels)` (the same, the run read in batches gathered into
shared memory by the tile's block; GPUs), `composite_tiles(pixels)` (one thread per tile,
splat-major, for CPUs). Every compositor takes its steps with `blend_step`. Records are columns of a
(REC_FIELDS, R) array; the shared compositor reads no records: its keys' values are Gaussians, each projected
into the tile's view by the lane that gathers it, and `write_splats` then writes keys only.
"""

import math

import warp as wp

from .intrinsics import (
    bit_count64,
    block_done,
    cuda_build,
    float_bits_as_int,
    int_bits_as_float,
    lowest_set_bit64,
    thread_alone,
    warp_ballot,
    warp_max,
)
from .splat import (
    Optics,
    Splats,
    camera_centre,
    camera_point,
    cull_reach,
    frustum_limits,
    screen_covariance,
    sh_colour,
)


PUBLISHED_STOP = 1.0e-4  # a pixel stops before its transmittance would fall below this (the Inria code's and gsplat's)
# the transmittance a finished pixel keeps (negated) in the tile compositor where it absorbed the rest (T = 0)
ABSORBED = wp.constant(1.0e-30)


def stop_rule(saturate_below: float | None) -> tuple[float, bool]:
    """(t_stop, absorb) of `blend_step` for RenderConfig.saturate_below: (PUBLISHED_STOP, False) for None, else
    (saturate_below, True); a value outside (0, 0.5] is refused."""
    if saturate_below is None:
        return PUBLISHED_STOP, False
    tau = float(saturate_below)
    if not 0.0 < tau <= 0.5:
        raise ValueError(f"saturate_below must lie in (0, 0.5] or be None, got {saturate_below!r}")
    return tau, True


def stop_suffix(saturate_below: float | None) -> str:
    """The name suffix of a compositor build with a saturation threshold ("" for the published stop)."""
    if saturate_below is None:
        return ""
    return "_sat" + f"{float(saturate_below):.6g}".replace(".", "p").replace("-", "m").replace("+", "")


@wp.func
def splat_sigma(mx: float, my: float, qa: float, qb: float, qc: float, px: float, py: float) -> float:
    """sigma = 1/2 d^T conic d at pixel centre (px, py), d = (px, py) - mean, conic [[qa, qb], [qb, qc]]."""
    dx = px - mx
    dy = py - my
    return 0.5 * (qa * dx * dx + qc * dy * dy) + qb * dx * dy


@wp.func
def splat_alpha(mx: float, my: float, qa: float, qb: float, qc: float, o: float, px: float, py: float) -> float:
    """alpha = min(0.99, o exp(-sigma)) at pixel centre (px, py), sigma = `splat_sigma`; 0 outside the support
    (sigma > 4.5, i.e. beyond 3 sigma, or alpha < 1/255)."""
    sigma = splat_sigma(mx, my, qa, qb, qc, px, py)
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
def blend_step(alpha: float, colour: wp.vec3, z: float, col: wp.vec3, dep: float, trans: float, t_stop: float, absorb: bool):
    """One front-to-back step of a pixel with colour sum C, depth sum and transmittance T over a Gaussian of
    alpha, colour c and depth z: T' = T (1 - alpha); where T' >= t_stop, C += alpha T c, depth += alpha T z, T = T';
    else the pixel is done, and either nothing is added (absorb False: the published stop, t_stop = 1e-4) or the
    Gaussian absorbs the light left, C += T c, depth += T z, T = 0 (absorb True, `stop_rule`: the light of the
    Gaussians behind, less than t_stop / (1 - alpha) of the pixel's, is replaced by c). (C, depth, T, done) after it."""
    next_trans = trans * (1.0 - alpha)
    done = next_trans < t_stop
    weight = alpha * trans
    if absorb:
        taken = wp.where(done, trans, weight)
        return col + taken * colour, dep + taken * z, wp.where(done, 0.0, next_trans), done
    return wp.where(done, col, col + weight * colour), wp.where(done, dep, dep + weight * z), wp.where(done, trans, next_trans), done


@wp.func
def blend_pixel(
    v: int, i: int, j: int, tile: int,
    values: wp.array(dtype=int), tile_start: wp.array(dtype=int), tile_end: wp.array(dtype=int), records: wp.array2d(dtype=float),
    background: wp.vec3, t_stop: float, absorb: bool, rgb: wp.array4d(dtype=float), alpha_out: wp.array3d(dtype=float),
    depth_out: wp.array3d(dtype=float),
):
    """Front-to-back compositing of pixel (v, i, j) over the depth-sorted records of its tile (`blend_step`'s stop rule)."""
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
        col, dep, trans, done = blend_step(alpha, wp.vec3(records[6, p], records[7, p], records[8, p]), records[9, p], col, dep, trans, t_stop, absorb)
        if done:
            break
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
    t_stop: float,
    absorb: int,
    rgb: wp.array4d(dtype=float),
    alpha_out: wp.array3d(dtype=float),
    depth_out: wp.array3d(dtype=float),
):
    """One thread per pixel, dim (tiles, tile pixels): consecutive threads are pixels of one tile, so a GPU
    warp walks one list in step. (t_stop, absorb): the stop rule, `stop_rule` (absorb 0 or 1)."""
    tile, lane = wp.tid()
    pix = tile_pixel(tile, lane, tiles_x, tiles_per_view, tile_size)
    if in_image(pix, alpha_out):
        blend_pixel(pix[0], pix[1], pix[2], tile, values, tile_start, tile_end, records, background, t_stop, absorb != 0, rgb, alpha_out, depth_out)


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
    sigma = splat_sigma(mx, my, qa, qb, qc, px, py)
    alpha = wp.min(0.99, o * wp.exp(-sigma))
    return wp.where(sigma < 0.0 or sigma > 4.5 or alpha < 1.0 / 255.0, 0.0, alpha)


@wp.func
def masked_blend(alpha: float, colour: wp.vec3, z: float, col: wp.vec3, dep: float, trans: float, done: int, t_stop: float, absorb: bool):
    """`blend_step` by selects (no branch), taken only where alpha > 0 and the pixel is not done (done: 0 or 1).
    (col, dep, trans, done) after it."""
    next_col, next_dep, next_trans, stop = blend_step(alpha, colour, z, col, dep, trans, t_stop, absorb)
    live = done == 0 and alpha > 0.0
    return wp.where(live, next_col, col), wp.where(live, next_dep, dep), wp.where(live, next_trans, trans), wp.where(live and stop, 1, done)


REC_SHARED = 12  # the shared compositor's floats a gathered Gaussian (48-byte, 16-byte aligned rows)
RecordShared = wp.types.vector(length=REC_SHARED, dtype=float)  # one row's fields, in `gaussian_row`'s order


@wp.func
def gaussian_row(splats: Splats, g: int, viewmats: wp.array(dtype=wp.mat44), v: int, cam: Optics) -> RecordShared:
    """Gaussian g, which `write_splats` kept in view v, projected there as the shared compositor's row (mean x, y,
    extent x, y | conic a, b, c, opacity | r, g, b, depth): `project_one`'s floats (the same `camera_point`,
    `screen_covariance` and expressions, without its culls and tiles; equal where the compiler contracts the two
    builds alike) and `sh_colour`. (The view matrix is read here, at each gather, rather than held through the
    blend loop: 16 registers.)"""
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
def box_misses_rows(mx: float, my: float, ex: float, ey: float, x0: float, x1: float, y0: float, y1: float) -> bool:
    """Whether a support box (centre (mx, my), half widths (ex, ey) pixels, widened by 1 % + 0.1 px against rounding
    in the conic) misses every pixel centre of [x0, x1] x [y0, y1]: no pixel there can have alpha > 0."""
    gx = cull_reach(ex)
    gy = cull_reach(ey)
    return mx + gx < x0 or mx - gx > x1 or my + gy < y0 or my - gy > y1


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


@wp.func
def cover_ballots(cover: int, lane: int) -> int:
    """CUDA, every lane of a warp converged: lane t of the warp (t < 16) gets the ballot of bit t of the warp's
    cover words (`box_cover_word`, one a lane, each lane's record): bit k of lane r's word (r < 8) is set where
    record k reaches the tile's row r, of lane 8 + c's where it reaches column c. Sixteen votes a batch in place
    of each lane testing every record of the batch (the shared compositor's pixel masks)."""
    word = int(0)
    own = lane & 31
    for t in range(16):
        b = warp_ballot((cover >> t) & 1)
        if t == own:
            word = b
    return word


# CUDA register budget a thread of the shared compositor's build, by tile pixels (`__maxnreg__`; absent: the
# compiler's choice): 80 for 8x8 tiles keeps more blocks resident without spills (tools/cuda_registers.py counts them).
SHARED_MAX_REGISTERS = {64: 80}


def composite_shared(pixels: int, fast_math: bool = False, saturate_below: float | None = None):
    """The per-pixel blending of `composite_pixels`, a tile's list read in batches gathered into shared memory by
    the tile's block of `pixels` lanes (a compile-time constant: tile_size^2, at most 32x32), lane k gathering entry k
    of a batch: the list's values are Gaussians, and the lane projects its Gaussian into the tile's view itself
    (`gaussian_row`), so the binning writes keys only (`write_splats` with gather 1) and no record buffer is held.
    A block stops when all its pixels are done (on CUDA one barrier that ANDs their done flags, `block_done`).
    Launch with `wp.launch(dim=(tiles, kernel.shared_threads), block_dim=kernel.shared_threads)` (not
    launch_tiled, whose CPU block width 1 would drop the pixel index). On a CPU (block width 1) each thread
    gathers the batches itself: the same sums in the same order.

    Which records a lane blends. Tiles of at most 8x8 (batches of at most 64): the lane that gathers a Gaussian
    also writes, in place of its extent x, which rows and columns of the tile its widened support box reaches
    (`box_cover_word`, separable); a lane's 64-bit mask over the batch is the AND of its row's and its column's
    bits (on CUDA from sixteen warp ballots, `cover_ballots`; on a CPU, or for tiles whose warps have fewer than
    16 lanes, each lane tests every word), and it blends only its set bits, nearest first, two a turn (both alphas
    computed before either blend), its warp's lanes in step for the warp's largest count (`warp_max`). Larger
    tiles: each lane tests the record's box against its warp's pixel rows (the same rows for the whole warp, so
    the branch does not diverge) and the warp skips a record that reaches none. A skipped record has alpha 0 at
    the pixel, so either way the image is that of `composite_pixels`, bit for bit.

    A pixel whose T would fall below its stop (`blend_step`) stays in the loop with its updates masked by selects (`masked_blend`)
    rather than leaving it: a divergent exit there runs a warp's lanes almost one at a time. Alphas are computed
    without branches (`splat_alpha_select`). fast_math: build with Warp's fast_math (on CUDA `--use_fast_math`);
    the CUDA register budget is `SHARED_MAX_REGISTERS`'. saturate_below: the stop rule (`stop_rule`), constants of the build."""
    t_stop, absorb = stop_rule(saturate_below)
    key = (pixels, bool(fast_math), saturate_below if saturate_below is None else t_stop)
    if key in _SHARED_KERNELS:
        return _SHARED_KERNELS[key]
    side = math.isqrt(pixels)
    if side < 1 or side * side != pixels or pixels > 1024:
        raise ValueError(f"composite_shared: pixels must be a tile's pixel count (a square of at most 32x32), got {pixels}")
    own = pixels <= 64  # a lane's own mask over the batch
    # the votes (`cover_ballots`) need 16 lanes in every warp of the block for the 16 words: not 6x6 tiles (a
    # warp of 4), which count with the loop on CUDA too
    own_votes = own and (pixels % 32 == 0 or pixels % 32 >= 16)
    max_registers = SHARED_MAX_REGISTERS.get(pixels)
    batch = pixels  # the block's threads, and the records a batch
    T_STOP = wp.constant(t_stop)
    ABSORB = wp.constant(absorb)
    TILE_SIDE = wp.constant(side)
    LAST_COLUMN = wp.constant(float(side - 1))
    # rows past its first that a warp's 32 consecutive pixel indices span (they start at 32 w)
    LAST_WARP_ROW = wp.constant(float(min(side - 1, 32 // side - 1 if 32 % side == 0 else 31 // side + 1)))

    def kernel(
        values: wp.array(dtype=int),
        tile_start: wp.array(dtype=int),
        tile_end: wp.array(dtype=int),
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
        cover_sel = (1 << (lane // TILE_SIDE)) | (1 << (8 + lane % TILE_SIDE))  # masks: this pixel's row and column bits
        x0 = float(tile_left) + 0.5
        y0 = float(top + ((lane // 32) * 32) // TILE_SIDE) + 0.5
        trans = float(1.0)
        col = wp.vec3(0.0)
        dep = float(0.0)
        done = int(1)
        if inside:
            done = 0
        start = tile_start[tile]
        end = tile_end[tile]
        rec = wp.tile_zeros(shape=(batch, REC_SHARED), dtype=float, storage="shared")  # (k, field)
        for b in range((end - start + batch - 1) // batch):
            s = start + b * batch
            n = wp.min(batch, end - s)
            if thread_alone(wp.block_dim()):  # a CPU thread is its own block: it gathers the whole batch
                for k in range(n):
                    row = gaussian_row(splats, values[s + k], viewmats, v, cam)
                    for f in range(REC_SHARED):
                        rec[k, f] = row[f]
                    if wp.static(own):  # the box as rows and columns of the tile, in place of the extent x
                        rec[k, 2] = int_bits_as_float(box_cover_word(row[0], row[1], row[2], row[3], tile_left, top, TILE_SIDE))
            else:  # lane k gathers entry k of the batch
                mine = RecordShared()
                if lane < n:
                    mine = gaussian_row(splats, values[s + lane], viewmats, v, cam)
                    if wp.static(own):  # (its bits in the float's: no conversion either way)
                        mine[2] = int_bits_as_float(box_cover_word(mine[0], mine[1], mine[2], mine[3], tile_left, top, TILE_SIDE))
                if wp.static(own_votes):
                    if cuda_build():  # the warp's row and column votes, in place of the extent y (lanes past n: no bits)
                        mine[3] = int_bits_as_float(cover_ballots(float_bits_as_int(mine[2]), lane))
                wp.tile_assign(wp.tile_transpose(rec), wp.tile(mine))  # (synchronises the block)
            if wp.static(own):  # the lane's own mask over the batch, its set bits blended in depth order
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
                for _run in range((warp_max(bit_count64(mine_bits)) + 1) // 2):  # two set bits a turn (every lane of the warp converged here)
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
                    col, dep, trans, done = masked_blend(alpha, wp.vec3(rec[k, 8], rec[k, 9], rec[k, 10]), rec[k, 11], col, dep, trans, done, T_STOP, ABSORB)
                    col, dep, trans, done = masked_blend(alpha2, wp.vec3(rec[k2, 8], rec[k2, 9], rec[k2, 10]), rec[k2, 11], col, dep, trans, done, T_STOP, ABSORB)
            elif done == 0:
                for k in range(n):  # the warp cull (a done lane skips too: a warp done mid-batch stops blending at once)
                    mx = rec[k, 0]
                    my = rec[k, 1]
                    if not (box_misses_rows(mx, my, rec[k, 2], rec[k, 3], x0, x0 + LAST_COLUMN, y0, y0 + LAST_WARP_ROW) or done != 0):
                        alpha = splat_alpha_select(mx, my, rec[k, 4], rec[k, 5], rec[k, 6], rec[k, 7], px, py)
                        col, dep, trans, done = masked_blend(alpha, wp.vec3(rec[k, 8], rec[k, 9], rec[k, 10]), rec[k, 11], col, dep, trans, done, T_STOP, ABSORB)
            if block_done(done):  # (the block's barrier before the next batch's gather)
                break
        if inside:
            finish_pixel(v, i, j, col, dep, trans, background, rgb, alpha_out, depth_out)

    kernel.__name__ = kernel.__qualname__ = f"composite_shared_{pixels}" + ("_fast" if fast_math else "") + stop_suffix(saturate_below)
    # wp.tile(mine) holds one record a thread, so the module is built for blocks of `batch` threads
    options = {"block_dim": batch, "fast_math": bool(fast_math)}
    built = wp.kernel(kernel, module="unique", module_options=options, cuda_max_registers=max_registers)
    built.shared_threads = batch  # the launch's threads a tile (its block)
    _SHARED_KERNELS[key] = built
    return built


_TILE_KERNELS: dict = {}


def composite_tiles(pixels: int, fast_math: bool = False, saturate_below: float | None = None):
    """The same blending as `composite_pixels`, one thread per tile (v, ty, tx), splat-major (for CPUs): the
    kernel for tiles of `pixels` pixels (tile_size^2, a compile-time constant), built once.

    Each depth-sorted record visits only the tile pixels inside its support's
    bounding box, so a pixel's sum runs over the same records in the same order
    as in `composite_pixels` (those outside the box fail its support test there).
    While running, the tile's transmittances T (negated once a pixel is finished), colour sums and weighted
    depth sums are the thread's own: five local vectors of `pixels` floats, written to the outputs at the end
    (less time than keeping them in the output arrays on a CPU core, the image bit for bit).
    Launch with `wp.launch(composite_tiles(tile_size ** 2), dim=(views, tiles_y, tiles_x), ...)`.
    fast_math: built with Warp's fast_math (as `composite_shared`'s). saturate_below: the stop rule (`stop_rule`),
    constants of the build; a pixel that absorbed the rest keeps -ABSORBED for its T = 0.
    """
    t_stop, absorb = stop_rule(saturate_below)
    key = (pixels, bool(fast_math), saturate_below if saturate_below is None else t_stop)
    if key in _TILE_KERNELS:
        return _TILE_KERNELS[key]
    side = math.isqrt(pixels)
    if side < 1 or side * side != pixels:
        raise ValueError(f"composite_tiles: pixels must be a tile's pixel count (a square), got {pixels}")
    TileFloats = wp.types.vector(length=pixels, dtype=float)
    T_STOP = wp.constant(t_stop)
    ABSORB = wp.constant(absorb)
    SIDE = wp.constant(side)  # the build's tile side: its vectors' layout (the tile_size argument is the launch's shared contract)

    def kernel(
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
        v, ty, tx = wp.tid()
        h = alpha_out.shape[1]
        w = alpha_out.shape[2]
        i0 = ty * SIDE
        j0 = tx * SIDE
        i1 = wp.min(i0 + SIDE, h) - 1
        j1 = wp.min(j0 + SIDE, w) - 1
        trans = TileFloats(1.0)  # pixel (i, j) at (i - i0) * SIDE + j - j0
        red = TileFloats(0.0)
        green = TileFloats(0.0)
        blue = TileFloats(0.0)
        depth = TileFloats(0.0)
        remaining = (i1 - i0 + 1) * (j1 - j0 + 1)
        tile = v * tiles_per_view + ty * tiles_x + tx
        for k in range(tile_start[tile], tile_end[tile]):
            p = values[k]
            mx = records[0, p]
            my = records[1, p]
            box = support_box(mx, my, records[10, p], records[11, p], i0, i1, j0, j1)  # the pixels of this tile it can reach
            if box[0] > box[1] or box[2] > box[3]:
                continue
            qa = records[2, p]
            qb = records[3, p]
            qc = records[4, p]
            o = records[5, p]
            c = wp.vec3(records[6, p], records[7, p], records[8, p])
            z = records[9, p]
            for i in range(box[0], box[1] + 1):
                row = (i - i0) * SIDE - j0
                for j in range(box[2], box[3] + 1):
                    q = row + j
                    t = trans[q]
                    if t < 0.0:
                        continue
                    alpha = splat_alpha(mx, my, qa, qb, qc, o, float(j) + 0.5, float(i) + 0.5)
                    if alpha == 0.0:
                        continue
                    sums, dep, next_trans, done = blend_step(alpha, c, z, wp.vec3(red[q], green[q], blue[q]), depth[q], t, T_STOP, ABSORB)
                    if done:
                        if wp.static(absorb):  # the rest absorbed: its sums taken, T = 0
                            red[q] = sums[0]
                            green[q] = sums[1]
                            blue[q] = sums[2]
                            depth[q] = dep
                            trans[q] = -ABSORBED
                        else:
                            trans[q] = -t
                        remaining -= 1
                        continue
                    red[q] = sums[0]
                    green[q] = sums[1]
                    blue[q] = sums[2]
                    depth[q] = dep
                    trans[q] = next_trans
            if remaining == 0:
                break
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                q = (i - i0) * SIDE + j - j0
                finish_pixel(v, i, j, wp.vec3(red[q], green[q], blue[q]), depth[q], wp.abs(trans[q]), background, rgb, alpha_out, depth_out)

    kernel.__name__ = kernel.__qualname__ = f"composite_tiles_{pixels}" + ("_fast" if fast_math else "") + stop_suffix(saturate_below)
    built = wp.kernel(kernel, module="unique", module_options={"fast_math": True} if fast_math else None)
    _TILE_KERNELS[key] = built
    return built
