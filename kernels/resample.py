"""Warp kernels that resample rendered images.

`box_downsample`: a render at s times the width and height, averaged over each s x s block of pixels, i.e. the
image a camera of the lower resolution integrates over each of its pixels' areas (as an image resized with
OpenCV's INTER_AREA by an integer factor):
    rgb(v, i, j) = 1/s^2 sum_{a, b < s} rgb'(v, s i + a, s j + b),   alpha likewise,
    depth(v, i, j) = sum alpha' depth' / sum alpha' over the block (0 where the block's alpha is 0),
depth' being the expected depth normalised by alpha' (RenderResult.depth), so the block's expected depth is
normalised by the block's alpha.
"""

import warp as wp


@wp.kernel
def box_downsample(
    rgb_hi: wp.array4d(dtype=float),
    alpha_hi: wp.array3d(dtype=float),
    depth_hi: wp.array3d(dtype=float),
    s: int,
    rgb: wp.array4d(dtype=float),
    alpha: wp.array3d(dtype=float),
    depth: wp.array3d(dtype=float),
):
    v, i, j = wp.tid()
    r = float(0.0)
    g = float(0.0)
    b = float(0.0)
    a = float(0.0)
    z = float(0.0)
    for di in range(s):
        for dj in range(s):
            y = s * i + di
            x = s * j + dj
            r += rgb_hi[v, y, x, 0]
            g += rgb_hi[v, y, x, 1]
            b += rgb_hi[v, y, x, 2]
            w = alpha_hi[v, y, x]
            a += w
            z += w * depth_hi[v, y, x]
    inv = 1.0 / float(s * s)
    rgb[v, i, j, 0] = r * inv
    rgb[v, i, j, 1] = g * inv
    rgb[v, i, j, 2] = b * inv
    alpha[v, i, j] = a * inv
    depth[v, i, j] = wp.where(a > 0.0, z / a, 0.0)
