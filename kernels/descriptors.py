"""Warp kernels of the weight-free VLAD image descriptor, batched over views.

1. `image_gradients`, dim (V, H, W): grey = 0.299 R + 0.587 G + 0.114 B,
   central differences -> magnitude m and orientation theta in [0, 2 pi),
   stored as its two nearest of B bins: b = theta B / (2 pi), bin floor(b) mod B
   with weight 1 - frac(b), the next with frac(b).
2. `cell_histograms(B)`, dim (V, Py Px, C^2), then `finish_patches`, dim (V, Py Px):
   a SIFT-like descriptor per patch of P x P pixels on a stride-S grid:
   C x C spatial cells x B orientation bins, votes m * w (w the Gaussian
   window of sigma = P / 2, tabulated once by `gaussian_window`) split
   linearly between the two nearest bins, one thread per cell;
   L2-normalised, clipped at 0.2, renormalised; then three chromaticity dims
   of the patch's mean colour (exposure-invariant), so two walls of one
   texture in different tints differ. Patches with too little gradient
   energy are marked invalid (all zero).
3. `assign_words`, dim (V, N): nearest visual word c_k of each valid descriptor.
4. `vlad_residuals`, dim (V, dim): v_k = sum_{x: NN(x) = k} (x - c_k);
   `intra_normalise`, dim (V, K): each v_k to unit L2 norm.
5. `normalise_rows`, dim (V, K dim): global L2 normalisation of each VLAD vector (by sqrt of
   its number of non-empty, now unit, word blocks).
6. `partial_dots`, dim (V, blocks of 64 dims), then `cosine_dissimilarity`, dim V:
   D = (1 - <g, v>) / 2, clipped to [0, 1].
"""

import warp as wp

TWO_PI = wp.constant(6.283185307179586)


@wp.kernel
def image_gradients(
    rgb: wp.array4d(dtype=float),
    bins: int,
    magnitude: wp.array3d(dtype=float),
    orientation_bin: wp.array3d(dtype=int),
    orientation_frac: wp.array3d(dtype=float),
):
    v, i, j = wp.tid()
    h = rgb.shape[1]
    w = rgb.shape[2]
    jl = wp.max(j - 1, 0)
    jr = wp.min(j + 1, w - 1)
    iu = wp.max(i - 1, 0)
    idn = wp.min(i + 1, h - 1)
    gl = 0.299 * rgb[v, i, jl, 0] + 0.587 * rgb[v, i, jl, 1] + 0.114 * rgb[v, i, jl, 2]
    gr = 0.299 * rgb[v, i, jr, 0] + 0.587 * rgb[v, i, jr, 1] + 0.114 * rgb[v, i, jr, 2]
    gu = 0.299 * rgb[v, iu, j, 0] + 0.587 * rgb[v, iu, j, 1] + 0.114 * rgb[v, iu, j, 2]
    gd = 0.299 * rgb[v, idn, j, 0] + 0.587 * rgb[v, idn, j, 1] + 0.114 * rgb[v, idn, j, 2]
    gx = gr - gl
    gy = gd - gu
    magnitude[v, i, j] = wp.sqrt(gx * gx + gy * gy)
    a = wp.atan2(gy, gx)
    if a < 0.0:
        a = a + TWO_PI
    b = a / TWO_PI * float(bins)
    b0 = int(wp.floor(b))
    orientation_frac[v, i, j] = b - float(b0)
    orientation_bin[v, i, j] = b0 % bins


@wp.kernel
def gaussian_window(patch: int, window: wp.array2d(dtype=float)):
    """window[i, j] = exp(-(dx^2 + dy^2) / (2 sigma^2)), d from the patch centre, sigma = P / 2."""
    di, dj = wp.tid()
    half = float(patch) * 0.5
    inv_two_sigma2 = 1.0 / (2.0 * half * half)
    dy = float(di) + 0.5 - half
    dx = float(dj) + 0.5 - half
    window[di, dj] = wp.exp(-(dx * dx + dy * dy) * inv_two_sigma2)


_HISTOGRAM_KERNELS = {}


def cell_histograms(bins: int):
    """The kernel for B = `bins` orientation bins (a compile-time constant, so a cell's B bins add up in a
    local vector, not in read-modify-writes of global memory: the same sums in the same order)."""
    if bins in _HISTOGRAM_KERNELS:
        return _HISTOGRAM_KERNELS[bins]
    hist_t = wp.types.vector(length=bins, dtype=float)

    def kernel(
        rgb: wp.array4d(dtype=float),
        magnitude: wp.array3d(dtype=float),
        orientation_bin: wp.array3d(dtype=int),
        orientation_frac: wp.array3d(dtype=float),
        window: wp.array2d(dtype=float),
        stride: int,
        cells: int,
        patches_x: int,
        desc: wp.array3d(dtype=float),
        cell_energy: wp.array3d(dtype=float),
        cell_colour: wp.array3d(dtype=wp.vec3),
    ):
        """One thread per (view, patch n, cell c): the cell's B orientation bins desc[v, n, c B + b] (votes
        m w split between the two nearest bins), its share of the patch's weighted gradient energy and of
        its window-weighted colour sum. Patch n = py * patches_x + px; cell c = cy * cells + cx."""
        v, n, c = wp.tid()
        patch = window.shape[0]
        size = patch // cells
        py = n // patches_x
        px = n - py * patches_x
        cy = c // cells
        cx = c - cy * cells
        hist = hist_t()
        energy = float(0.0)
        mean = wp.vec3(0.0)
        for di in range(cy * size, cy * size + size):
            yy = py * stride + di
            for dj in range(cx * size, cx * size + size):
                xx = px * stride + dj
                win = window[di, dj]
                mean = mean + win * wp.vec3(rgb[v, yy, xx, 0], rgb[v, yy, xx, 1], rgb[v, yy, xx, 2])
                m = magnitude[v, yy, xx]
                if m > 0.0:
                    wgt = m * win
                    energy += wgt
                    b0 = orientation_bin[v, yy, xx]
                    frac = orientation_frac[v, yy, xx]
                    b1 = b0 + 1
                    if b1 == bins:
                        b1 = 0
                    hist[b0] = hist[b0] + wgt * (1.0 - frac)
                    hist[b1] = hist[b1] + wgt * frac
        k0 = c * bins
        for b in range(bins):
            desc[v, n, k0 + b] = hist[b]
        cell_energy[v, n, c] = energy
        cell_colour[v, n, c] = mean

    kernel.__name__ = kernel.__qualname__ = f"cell_histograms_{bins}"
    _HISTOGRAM_KERNELS[bins] = wp.kernel(kernel, module="unique")
    return _HISTOGRAM_KERNELS[bins]


@wp.kernel
def finish_patches(
    cell_energy: wp.array3d(dtype=float),
    cell_colour: wp.array3d(dtype=wp.vec3),
    min_energy: float,
    colour_weight: float,
    dim: int,
    desc: wp.array3d(dtype=float),
):
    """desc[v, n]: the C x C x B histogram SIFT-normalised (L2, clip at 0.2, L2), then 3 chromaticity dims
    colour_weight * (c / (r + g + b) - 1/3) of the window-weighted mean colour c; all zero (invalid)
    when the patch's gradient energy is below min_energy."""
    v, n = wp.tid()
    energy = float(0.0)
    mean = wp.vec3(0.0)
    for c in range(cell_energy.shape[2]):
        energy += cell_energy[v, n, c]
        mean = mean + cell_colour[v, n, c]
    if energy < min_energy:
        for k in range(dim + 3):
            desc[v, n, k] = 0.0
        return
    for rep in range(2):
        ss = float(0.0)
        for k in range(dim):
            ss += desc[v, n, k] * desc[v, n, k]
        inv = 1.0 / wp.sqrt(wp.max(ss, 1e-12))
        for k in range(dim):
            x = desc[v, n, k] * inv
            if rep == 0:
                x = wp.min(x, 0.2)
            desc[v, n, k] = x
    total = mean[0] + mean[1] + mean[2]
    for c in range(3):
        x = float(0.0)
        if total > 1.0e-6:
            x = colour_weight * (mean[c] / total - 1.0 / 3.0)
        desc[v, n, dim + c] = x


@wp.kernel
def assign_words(
    desc: wp.array3d(dtype=float),
    vocab: wp.array2d(dtype=float),
    words: wp.array2d(dtype=int),
):
    """words[v, n] = argmin_k |x - c_k|^2, or -1 for an invalid (all-zero) descriptor."""
    v, n = wp.tid()
    dim = desc.shape[2]
    norm = float(0.0)
    for d in range(dim):
        norm += desc[v, n, d] * desc[v, n, d]
    if norm == 0.0:
        words[v, n] = -1
        return
    best = int(0)
    best_d = float(1.0e30)
    for k in range(vocab.shape[0]):
        dist = float(0.0)
        for d in range(dim):
            diff = desc[v, n, d] - vocab[k, d]
            dist += diff * diff
            if dist >= best_d:  # the partial sum only grows: word k cannot win (same choice, less work)
                break
        if dist < best_d:
            best_d = dist
            best = k
    words[v, n] = best


@wp.kernel
def vlad_residuals(
    desc: wp.array3d(dtype=float),
    vocab: wp.array2d(dtype=float),
    words: wp.array2d(dtype=int),
    vlad: wp.array2d(dtype=float),
):
    """vlad[v, k * dim + d] = sum of residuals x_d - c_kd over the descriptors x assigned to word k; dim (V, dim):
    one thread per (view, descriptor dimension) walks the view's descriptors once, adding each to its word's block."""
    v, d = wp.tid()
    dim = desc.shape[2]
    for k in range(vocab.shape[0]):
        vlad[v, k * dim + d] = 0.0
    for n in range(desc.shape[1]):
        k = words[v, n]
        if k >= 0:
            vlad[v, k * dim + d] += desc[v, n, d] - vocab[k, d]


@wp.kernel
def intra_normalise(vlad: wp.array2d(dtype=float), dim: int, nonempty: wp.array2d(dtype=int)):
    """Each word's block vlad[v, k * dim : (k + 1) * dim] to unit L2 norm (left at zero when empty), and
    nonempty[v, k] = 1 if it is not; dim (V, K)."""
    v, k = wp.tid()
    base = k * dim
    ss = float(0.0)
    for d in range(dim):
        ss += vlad[v, base + d] * vlad[v, base + d]
    nonempty[v, k] = 0
    if ss > 0.0:
        nonempty[v, k] = 1
        inv = 1.0 / wp.sqrt(ss)
        for d in range(dim):
            vlad[v, base + d] = vlad[v, base + d] * inv


@wp.kernel
def normalise_rows(x: wp.array2d(dtype=float), nonempty: wp.array2d(dtype=int)):
    """x[v] / |x[v]| after `intra_normalise`: its n non-empty word blocks have unit norm, so |x[v]| = sqrt(n);
    one thread per entry, dim (V, K dim) (a thread per row summing K dim squares left a GPU idle)."""
    v, d = wp.tid()
    n = int(0)
    for k in range(nonempty.shape[1]):
        n += nonempty[v, k]
    if n > 0:
        x[v, d] = x[v, d] / wp.sqrt(float(n))


DOT_BLOCK = 64  # descriptor dims per partial dot product in `partial_dots`


@wp.kernel
def partial_dots(goal: wp.array2d(dtype=float), x: wp.array2d(dtype=float), partial: wp.array2d(dtype=float)):
    """partial[v, b] = sum of goal[0, d] x[v, d] over d in block b of DOT_BLOCK dims; dim (V, blocks)
    (a thread per view walking all K dim dims left a GPU nearly idle)."""
    v, b = wp.tid()
    dot = float(0.0)
    for d in range(b * DOT_BLOCK, wp.min((b + 1) * DOT_BLOCK, x.shape[1])):
        dot += goal[0, d] * x[v, d]
    partial[v, b] = dot


@wp.kernel
def cosine_dissimilarity(partial: wp.array2d(dtype=float), out: wp.array(dtype=float)):
    """D[v] = clip((1 - <goal, x[v]>) / 2, 0, 1) for unit (or zero) rows, from the blocks' partial dots."""
    v = wp.tid()
    dot = float(0.0)
    for b in range(partial.shape[1]):
        dot += partial[v, b]
    out[v] = wp.clamp(0.5 * (1.0 - dot), 0.0, 1.0)
