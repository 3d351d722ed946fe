"""How much of a tile's list the shared compositor's warps can skip: for sampled tiles of the test field's
headline views (64x48, 8x8 tiles, the splats as given), walk each depth-sorted list front to back in NumPy
(float64) as the compositor does, until every pixel of the tile is done, and count per (record, warp) pair
(a warp = 32 consecutive pixels, 4 rows of an 8x8 tile):

- box skips: the record's support box, widened by `rel` x the half width + `abs` pixels, misses the warp's
  pixel rows (`kernels.composite.box_misses_rows`, the compositor's cull); "violations" counts skipped pairs in
  which some pixel of the warp had alpha > 0 (any would change the image; the margin is there for rounding);
- no live lane: no pixel of the warp has alpha > 0 and is not yet done (what a branch around the update skips);
- warp done: every pixel of the warp is done (the rest of its batch is wasted work).

With --loops, instead: the blend loop's length under each shared-compositor design, over the same walks (a
batch = 32 records, one gathered a lane; a record counts for a warp while some pixel of it is not done):

- per warp (the default, blocks of two warps, a pixel a lane): the records whose box (the compositor's margin)
  reaches the warp's rows, summed over the tile's two warps;
- record masks (one warp, two pixels a lane: rows 0-3 and 4-7; the build, `record_masks=True`, went in the
  twenty-eighth session, 1.7x slower on an H200): the records whose box reaches either half;
- per-pixel masks (a lane's own mask over the batch; built for a pixel a lane as `pixel_masks=True`): the
  batch's largest count, over a warp's 32 lanes, of records whose box holds a not-done pixel centre of the
  lane (two pixels a lane and batches of 32, or a pixel a lane, two warps and batches of 64), against the
  lanes' mean (the loop's divergence);
- the useful blends (pixels with alpha > 0 not yet done), and every (not-done pixel, box holding it) pair
  spread evenly over the lanes: the bound for any design that evaluates only inside the boxes.

With --edges, instead: how far beyond its support box a thin splat's float32 conic still gives alpha > 0,
the case the box's margin is for. For 2-D covariances R diag(lambda, 0) R^T + 0.3 I (the projection's
dilation; lambda up to 1e6 px^2, a 3-sigma half length of 3,000 px) at 40 angles, the conic and the half
widths are computed in float32 as kernels/splat.py's projection does, and alpha in float32 as `splat_alpha`
does over a dense grid just inside and beyond the box, at opacities 0.99, 0.2 and 0.02 (the support cut at
3 sigma, and by alpha >= 1/255); it prints the largest overshoot, |d| / half width - 1, of a point with alpha > 0.

    python tools/cull_stats.py [--views 32] [--tiles 300] [--seed 1]
    python tools/cull_stats.py --edges
    python tools/cull_stats.py --loops [--views 32] [--tiles 300]
    python tools/cull_stats.py --pairs [--views 32]

With --pairs, instead: of every (record, tile) pair the binning wrote (all tiles of the views), the share with
no pixel centre of its tile at alpha > 0, and of the records the share with none in any tile.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from beings_warp import Camera, RenderConfig, Renderer, scenes  # noqa: E402
from beings_warp.bench import field_views  # noqa: E402

CULL_MARGIN = (1e-2, 0.1)  # (rel, abs px): the compositors' box margin, `kernels.splat.cull_reach`
MARGINS = [(0.0, 0.0), (1e-3, 0.01), CULL_MARGIN, (1e-2, 0.5), (1e-2, 1.0)]  # (rel, abs px)


OPACITIES = (0.99, 0.2, 0.02)  # 0.99: the support is 3 sigma (r2 = 9); below 0.354 alpha >= 1/255 sets it (r2 < 9)


def edge_overshoot(lam: float, theta: float, axis: int, opacity: float = 0.99, samples: int = 4001) -> float:
    """The largest |d_axis| / half width - 1 over grid points where `splat_alpha` is > 0 (float32, as the kernels:
    half widths sqrt(r2 Sigma'_ii) with r2 = min(9, 2 ln(255 o)); alpha 0 where sigma < 0, sigma > 4.5 or
    min(0.99, o exp(-sigma)) < 1/255)."""
    f32 = np.float32
    c, s = np.cos(theta), np.sin(theta)
    cov = np.array([[c, -s], [s, c]]) @ np.diag([lam, 0.0]) @ np.array([[c, s], [-s, c]])
    a, b, cc = f32(cov[0, 0] + 0.3), f32(cov[0, 1]), f32(cov[1, 1] + 0.3)
    det = f32(a * cc - b * b)
    qa, qb, qc = f32(cc / det), f32(-b / det), f32(a / det)
    o = f32(opacity)
    r2 = np.minimum(f32(9.0), f32(2.0) * np.log(f32(255.0) * o))
    half = np.sqrt(r2 * np.array([a, cc], np.float32))
    across = np.linspace(-half[1 - axis], half[1 - axis], samples).astype(f32)
    along = (half[axis] * np.linspace(0.999, 1.01, 111)).astype(f32)
    u, v = np.meshgrid(along, across, indexing="ij")
    dx, dy = (u, v) if axis == 0 else (v, u)
    sigma = f32(0.5) * (qa * dx * dx + qc * dy * dy) + qb * dx * dy
    alpha = np.minimum(f32(0.99), o * np.exp(-sigma))
    inside = (sigma >= 0) & (sigma <= 4.5) & (alpha >= f32(1.0 / 255.0))
    return float((np.abs(u[inside]) / half[axis]).max() - 1.0) if inside.any() else -1e-3


def edges() -> None:
    print("| lambda (px^2) | 3-sigma half length (px) | largest overshoot of alpha > 0 beyond the box |\n|---|---|---|")
    for lam in [1e2, 1e3, 1e4, 1e5, 1e6]:
        worst = max(edge_overshoot(lam, th, axis, o) for th in np.linspace(0.01, np.pi / 2 - 0.01, 40) for axis in (0, 1) for o in OPACITIES)
        print(f"| {lam:g} | {3 * np.sqrt(lam):.0f} | {max(worst, 0.0):.2e} x half width |")
    print(f"\nthe compositor's box margin: {CULL_MARGIN[0]:g} x half width + {CULL_MARGIN[1]:g} px")


def tile_centres(tx: int, ty: int, side: int) -> tuple[np.ndarray, np.ndarray]:
    """The pixel centres of tile (tx, ty), row-major (the compositor's lane order)."""
    ys, xs = np.mgrid[ty * side: ty * side + side, tx * side: tx * side + side]
    return xs.ravel() + 0.5, ys.ravel() + 0.5


def record_alpha(m: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """alpha of record(s) m (records columns, (12,) or (12, n) broadcast against px, py) at pixel centres, as
    `kernels.composite.splat_alpha`: 0 outside the support (sigma < 0, sigma > 4.5 or alpha < 1/255)."""
    dx, dy = px - m[0], py - m[1]
    sigma = 0.5 * (m[2] * dx * dx + m[4] * dy * dy) + m[3] * dx * dy
    alpha = np.minimum(0.99, m[5] * np.exp(-sigma))
    return np.where((sigma < 0) | (sigma > 4.5) | (alpha < 1 / 255), 0.0, alpha)


def blend_step(m: np.ndarray, px: np.ndarray, py: np.ndarray, trans: np.ndarray, done: np.ndarray) -> tuple:
    """One record m (a records column) blended into the tile's pixels as `kernels.composite.splat_alpha` and the
    masked blend do: (alpha, live, trans, done) after it, live = not done and alpha > 0 before it."""
    alpha = record_alpha(m, px, py)
    live = ~done & (alpha > 0)
    next_trans = trans * (1 - alpha)
    stop = live & (next_trans < 1e-4)
    return alpha, live, np.where(live & ~stop, next_trans, trans), done | stop


def walk_loops(rec: np.ndarray, order: np.ndarray, tx: int, ty: int) -> dict:
    """Loop lengths of one 8x8 tile's depth-sorted list `order` (record indices) walked as `main` walks it."""
    px, py = tile_centres(tx, ty, 8)
    trans, done = np.ones(64), np.zeros(64, bool)
    out = dict(records=0, useful=0, in_box=0, per_warp=0, record_masks=0, pixel_masks_x2=0, pixel_masks_x2_mean=0.0, pixel_masks_x1=0)
    pair_count, pixel_count = np.zeros(32, int), np.zeros(64, int)  # a batch's per-lane counts: 32 records, 64 records
    for i, r in enumerate(order):
        m = rec[:, r]
        gx, gy = (m[10:12] * (1 + CULL_MARGIN[0]) + CULL_MARGIN[1])  # the compositor's box margin
        inbox = (np.abs(px - m[0]) <= gx) & (np.abs(py - m[1]) <= gy)
        # rows 0-3 and 4-7 (the two warps, or the two halves), each while some pixel of it is not done
        first, second = inbox[:32].any() and not done[:32].all(), inbox[32:].any() and not done[32:].all()
        out["per_warp"] += int(first) + int(second)
        out["record_masks"] += int(first or second)
        inbox &= ~done  # a lane's own mask: pixels not yet done
        out["in_box"] += int(inbox.sum())
        pair_count += inbox[:32] | inbox[32:]
        pixel_count += inbox
        _, live, trans, done = blend_step(m, px, py, trans, done)
        out["useful"] += int(live.sum())
        out["records"] += 1
        last = bool(done.all()) or i == len(order) - 1
        if i % 32 == 31 or last:  # a 32-record batch ends: one warp, two pixels a lane
            out["pixel_masks_x2"] += int(pair_count.max())
            out["pixel_masks_x2_mean"] += float(pair_count.mean())
            pair_count[:] = 0
        if i % 64 == 63 or last:  # a 64-record batch ends: two warps, a pixel a lane
            out["pixel_masks_x1"] += int(pixel_count[:32].max() + pixel_count[32:].max())
            pixel_count[:] = 0
        if done.all():
            break
    return out


def loops(rec: np.ndarray, values: np.ndarray, starts: np.ndarray, ends: np.ndarray, tiles: np.ndarray, tiles_x: int, tiles_per_view: int) -> None:
    total: dict = {}
    for t in tiles:
        ty, tx = divmod(int(t) % tiles_per_view, tiles_x)
        for k, v in walk_loops(rec, values[starts[t]: ends[t]], tx, ty).items():
            total[k] = total.get(k, 0) + v
    n = total["records"]
    print(f"# {len(tiles)} tiles of 8x8 sampled, {n} list entries walked, {total['useful']} useful blends "
          f"({total['useful'] / max(1, n):.2f} pixels a record), {total['in_box']} (pixel not done, box holds it) pairs\n")
    print("| design | warp loop iterations | pixels a lane an iteration | pixel slots | useful blends / slots |\n|---|---|---|---|---|")
    rows = (("per warp (the default: 2 warps, a pixel a lane)", "per_warp", 1), ("record masks (P,V: 1 warp, 2 pixels a lane)", "record_masks", 2),
            ("per-pixel masks, 1 warp, 2 pixels a lane (not built)", "pixel_masks_x2", 2),
            ("per-pixel masks, 2 warps, a pixel a lane, batches of 64 (X: pixel_masks=True)", "pixel_masks_x1", 1))
    for name, key, lanes in rows:
        slots = total[key] * 32 * lanes
        print(f"| {name} | {total[key]} | {lanes} | {slots} | {total['useful'] / max(1, slots):.1%} |")
    print(f"| every (pixel, box) pair spread evenly over 32 lanes (a bound) | {total['in_box'] / 32:.0f} | 1 | {total['in_box']} | "
          f"{total['useful'] / max(1, total['in_box']):.1%} |")
    print(f"\nper-pixel masks, two pixels a lane: the lanes' mean {total['pixel_masks_x2_mean']:.0f} iterations against the largest "
          f"lane's {total['pixel_masks_x2']} ({total['pixel_masks_x2'] / max(1e-9, total['pixel_masks_x2_mean']):.1f}x: the loop's divergence)")


def dead_pairs(rec: np.ndarray, values: np.ndarray, starts: np.ndarray, ends: np.ndarray, num_tiles: int, tiles_x: int,
               tiles_per_view: int, num_records: int) -> None:
    """Every (record, tile) pair of the lists: how many have no pixel of the tile with alpha > 0 (the binning's
    slack: such a pair changes no pixel), and how many records have none anywhere."""
    lengths = ends[:num_tiles] - starts[:num_tiles]
    tile = np.repeat(np.arange(num_tiles), lengths)
    recs = values[np.concatenate([np.arange(starts[t], ends[t]) for t in range(num_tiles)])]
    ty, tx = np.divmod(tile % tiles_per_view, tiles_x)
    ox, oy = tile_centres(0, 0, 8)
    live = np.zeros(len(recs), int)
    for a in range(0, len(recs), 100_000):
        b = slice(a, a + 100_000)
        m = rec[:, recs[b]][:, :, None]
        live[b] = (record_alpha(m, tx[b, None] * 8 + ox, ty[b, None] * 8 + oy) > 0).sum(1)
    per_record = np.bincount(recs, weights=live, minlength=num_records)
    print(f"# {num_records} records, {len(recs)} (record, tile) pairs over {num_tiles} 8x8 tiles\n")
    print(f"pairs with no pixel alpha > 0: {(live == 0).mean():.1%}; records with none anywhere: {(per_record == 0).mean():.1%}; "
          f"a live pair's pixels with alpha > 0: {live[live > 0].mean():.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--views", type=int, default=32, help="every (512 / views)-th of the 512 headline views")
    ap.add_argument("--tiles", type=int, default=300, help="tiles sampled")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--edges", action="store_true", help="the float32 overshoot of thin splats beyond their box instead")
    ap.add_argument("--loops", action="store_true", help="the blend loop's length under each shared-compositor design instead")
    ap.add_argument("--pairs", action="store_true", help="the (record, tile) pairs and records that change no pixel instead")
    args = ap.parse_args()
    if args.edges:
        return edges()
    scene = scenes.load("test-field").splats("hard").scene
    poses = field_views(512)[1][:: max(1, 512 // args.views)]
    side = 8
    r = Renderer(scene, Camera.from_fov(64, 48, 90.0), device="cpu", config=RenderConfig(tile_size=side, compositor="tiles"), cpu_threads=1)
    out = r.render(r.view_matrices(poses))
    b = r._workspaces[0].bufs
    values, starts, ends = b["values"].numpy(), b["tile_start"].numpy(), b["tile_end"].numpy()
    rec = b["records"].numpy().reshape(r.record_fields, -1).astype(np.float64)
    if args.pairs:
        return dead_pairs(rec, values, starts, ends, r.tiles_per_view * len(poses), r.tiles_x, r.tiles_per_view, out.num_records)
    rng = np.random.default_rng(args.seed)
    tiles = rng.choice(r.tiles_per_view * len(poses), min(args.tiles, r.tiles_per_view * len(poses)), replace=False)
    if args.loops:
        return loops(rec, values, starts, ends, tiles, r.tiles_x, r.tiles_per_view)
    skips, violations = np.zeros(len(MARGINS)), np.zeros(len(MARGINS))
    pairs = no_live = warp_done = walked = listed = 0
    rows_per_warp = 32 // side
    for t in tiles:
        s, e = starts[t], ends[t]
        listed += e - s
        local = t % r.tiles_per_view
        ty, tx = divmod(local, r.tiles_x)
        px, py = tile_centres(tx, ty, side)
        trans, done = np.ones(side * side), np.zeros(side * side, bool)
        for k in range(s, e):
            m = rec[:, values[k]]
            was_done = done
            alpha, live, trans, done = blend_step(m, px, py, trans, done)
            for w in range(side * side // 32):
                lanes = slice(32 * w, 32 * w + 32)
                pairs += 1
                x0, y0 = tx * side + 0.5, ty * side + w * rows_per_warp + 0.5
                x1, y1 = x0 + side - 1, y0 + rows_per_warp - 1
                for i, (rel, pad) in enumerate(MARGINS):
                    gx, gy = m[10] * (1 + rel) + pad, m[11] * (1 + rel) + pad
                    miss = m[0] + gx < x0 or m[0] - gx > x1 or m[1] + gy < y0 or m[1] - gy > y1
                    skips[i] += miss
                    violations[i] += miss and bool((alpha[lanes] > 0).any())
                no_live += not live[lanes].any()
                warp_done += was_done[lanes].all()
            walked += 1
            if done.all():
                break
    print(f"# {len(poses)} views of the test field at 64x48, {side}x{side} tiles, {len(tiles)} tiles sampled: "
          f"{walked} of {listed} list entries walked ({walked / max(1, listed):.0%}), {pairs} (record, warp) pairs\n")
    print("| box margin | pairs skipped by the box | violations |\n|---|---|---|")
    for (rel, pad), n, v in zip(MARGINS, skips, violations):
        print(f"| {rel:g} x half width + {pad:g} px | {n / pairs:.1%} | {int(v)} |")
    print(f"\nno live lane: {no_live / pairs:.1%}; every pixel of the warp done: {warp_done / pairs:.1%}")


if __name__ == "__main__":
    main()
