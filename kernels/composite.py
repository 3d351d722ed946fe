"""Warp kernels that blend the sorted tile lists into images, batched over views.

Front-to-back alpha blending of each pixel over its tile's run (the list kernels/splat.py sorts),
    sigma = 1/2 d^T conic d,  alpha = min(0.99, o exp(-sigma)),
    C = sum_i c_i alpha_i T_i,  T_{i+1} = T_i (1 - alpha_i),
skipping alpha < 1/255 and stopping before T would fall below 1e-4:
`composite_pixels` (one thread per pixel, a tile's pixels consecutive),
`composite_shared(batch)` (the same, the run read in batches gathered into
shared memory by the tile's block), `composite_tiles(pixels)` (one thread per tile,
splat-major, for CPUs). Records are columns of a (REC_FIELDS, R) array; a gathering shared compositor
(`composite_shared(gather=True)`) reads no records: its keys' values are Gaussians, each projected
into the tile's view by the lane that gathers it, and `write_splats` writes keys only.
"""

import math
from typing import Any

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
from .splat import Optics, Splats, camera_centre, camera_point, cull_reach, frustum_limits, screen_covariance, sh_colour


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
    of each lane testing every record of the batch (`composite_shared(pixel_masks=True)`)."""
    word = int(0)
    own = lane & 31
    for t in range(16):
        b = warp_ballot((cover >> t) & 1)
        if t == own:
            word = b
    return word


def composite_shared(
    pixels: int, max_registers: int | None = None, fast_math: bool = False, lane_pixels: int = 1, pixel_masks: bool | None = None,
    gather: bool = False, unroll: int = 1,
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
    vector loads (sm_90 PTX). Without pixel masks (the warp cull), each lane first tests the record's support box
    against the pixel rows of its warp (lanes 32w .. 32w + 31: the same rows for the whole warp, so the branch
    does not diverge) and the warp skips a record that reaches none of them: on 32 of the test field's
    headline views at 64x48 with 8x8 tiles, 42 % of the (record, warp) pairs a tile walks (44 % with no margin,
    24 % with 1 px; `python tools/cull_stats.py`), for one vector load and a few compares. A skipped
    record has alpha 0 at every pixel of those rows (the margin covers the conic's rounding), so the image is
    the same bit for bit. (The tenth session's layout, a field's batch a row, ten scalar loads a record and
    no cull, and the records build without the cull or with its update in a branch were options until the
    twentieth session; none can hold the lane masks or the gather, whose 8x8 build blends 512 headline views
    in 4.38 ms on an H100 against the fields layout's 6.7 on an H200: BENCHMARKS.md. The record masks with two
    pixels a lane, the packed Gaussian rows and the next entry's prefetch went in the twenty-eighth: an H200
    rendered the headline 1.7x slower with the first, no faster with the others.)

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
    same records in the same order with the same arithmetic: the image bit for bit (the sweep's variant `D`)."""
    gather = bool(gather)
    if lane_pixels not in (1, 2):
        raise ValueError(f"composite_shared: lane_pixels must be 1 or 2, got {lane_pixels!r}")
    two = lane_pixels == 2
    if pixel_masks is None:  # the default wherever it builds: tiles up to 8x8, a pixel a lane
        pixel_masks = not two and pixels <= 64
    own = bool(pixel_masks)
    if own and (two or pixels > 64):
        raise ValueError(f"composite_shared: pixel_masks needs one pixel a lane and tiles of at most 64 pixels, got {pixels} pixels, lane_pixels {lane_pixels}")
    # the votes (`cover_ballots`) need 16 lanes in every warp of the block for the 16 words: not 6x6 tiles (a
    # warp of 4), which count with the loop on CUDA too
    own_votes = own and (pixels % 32 == 0 or pixels % 32 >= 16)
    if unroll not in (1, 2) or (unroll == 2 and not own):
        raise ValueError(f"composite_shared: unroll must be 1, or 2 with pixel_masks, got {unroll!r} (pixel_masks {own})")
    pair_turns = unroll == 2
    key = (pixels, max_registers, fast_math, lane_pixels, own, gather, pair_turns)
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
        for b in range((end - start + batch - 1) // batch):
            s = start + b * batch
            n = wp.min(batch, end - s)
            if thread_alone(wp.block_dim()):  # a CPU thread is its own block: it gathers the whole batch
                for k in range(n):
                    r = values[s + k]
                    row = RecordShared()
                    if wp.static(gather):
                        row = gaussian_row(splats, r, viewmats, v, cam)
                    else:
                        row = shared_row(records, r)
                    for f in range(REC_SHARED):
                        rec[k, f] = row[f]
                    if wp.static(own):  # the box as rows and columns of the tile, in place of the extent x
                        rec[k, 2] = int_bits_as_float(box_cover_word(row[0], row[1], row[2], row[3], tile_left, top, TILE_SIDE))
            else:  # lane k gathers record k of the batch
                mine = RecordShared()
                if lane < n:
                    entry = values[s + lane]
                    if wp.static(gather):
                        mine = gaussian_row(splats, entry, viewmats, v, cam)
                    else:
                        mine = shared_row(records, entry)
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

    suffix = (f"_r{max_registers}" if max_registers else "") + ("_fast" if fast_math else "") + ("_x2" if two else "")
    suffix += ("_own" if own else "") + ("_gather" if gather else "") + ("_pairs" if pair_turns else "")
    kernel.__name__ = kernel.__qualname__ = f"composite_shared_{pixels}" + suffix
    # wp.tile(mine) holds one record a thread, so the module is built for blocks of `batch` threads
    options = {"block_dim": batch, "fast_math": fast_math}
    built = wp.kernel(kernel, module="unique", module_options=options, cuda_max_registers=max_registers)
    built.shared_threads = batch  # the launch's threads a tile (its block)
    built.gathers = gather  # its list's values are Gaussians (projected here), not records
    _SHARED_KERNELS[key] = built
    return built


_TILE_KERNELS: dict = {}


def composite_tiles(pixels: int, fast_math: bool = False):
    """The same blending as `composite_pixels`, one thread per tile (v, ty, tx), splat-major (for CPUs): the
    kernel for tiles of `pixels` pixels (tile_size^2, a compile-time constant), built once.

    Each depth-sorted record visits only the tile pixels inside its support's
    bounding box, so a pixel's sum runs over the same records in the same order
    as in `composite_pixels` (those outside the box fail its support test there).
    While running, the tile's transmittances T (negated once a pixel is finished), colour sums and weighted
    depth sums are the thread's own: five local vectors of `pixels` floats, written to the outputs at the end
    (6-8 % less time than keeping them in the output arrays on an AMD EPYC core, the image bit for bit:
    BENCHMARKS.md's twenty-second session).
    Launch with `wp.launch(composite_tiles(tile_size ** 2), dim=(views, tiles_y, tiles_x), ...)`.
    fast_math: built with Warp's fast_math (as `composite_shared`'s).
    """
    key = (pixels, bool(fast_math))
    if key in _TILE_KERNELS:
        return _TILE_KERNELS[key]
    side = math.isqrt(pixels)
    if side < 1 or side * side != pixels:
        raise ValueError(f"composite_tiles: pixels must be a tile's pixel count (a square), got {pixels}")
    TileFloats = wp.types.vector(length=pixels, dtype=float)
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
                    next_trans = t * (1.0 - alpha)
                    if next_trans < 0.0001:
                        trans[q] = -t
                        remaining -= 1
                        continue
                    weight = alpha * t
                    red[q] = red[q] + weight * c[0]
                    green[q] = green[q] + weight * c[1]
                    blue[q] = blue[q] + weight * c[2]
                    depth[q] = depth[q] + weight * z
                    trans[q] = next_trans
            if remaining == 0:
                break
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                q = (i - i0) * SIDE + j - j0
                finish_pixel(v, i, j, wp.vec3(red[q], green[q], blue[q]), depth[q], wp.abs(trans[q]), background, rgb, alpha_out, depth_out)

    kernel.__name__ = kernel.__qualname__ = f"composite_tiles_{pixels}" + ("_fast" if fast_math else "")
    built = wp.kernel(kernel, module="unique", module_options={"fast_math": True} if fast_math else None)
    _TILE_KERNELS[key] = built
    return built
