"""Dense photometric dissimilarity P(I_g, I) for refining a pose in the rendered domain (the last mile).

A global descriptor's D is built to recognise a place, not to measure how far a view is from a pose: near the
goal it is flat and bumpy (local minima a few centimetres apart). Direct image alignment compares the pixels
themselves after a Gaussian blur G_sigma, whose width sets how far the comparison still sees the goal; the zero-mean
normalised cross-correlation (ZNCC) makes it blind to a camera's offset per colour channel and to one gain shared by
the channels (a white balance that scales the channels apart still counts):

    g~ = (G_sigma * I - mean_c) / || G_sigma * I - mean_c ||,    P(I_g, I) = (1 - <g~_g, g~>) / 2   in [0, 1],

mean_c the per-channel mean over the image, the norm over every pixel and channel.
"""

from __future__ import annotations

import numpy as np


def normalised_blur(images: np.ndarray, sigma: float) -> np.ndarray:
    """g~ of each image (V, H, W, 3): blurred by G_sigma (pixels; 0 none), per-channel zero mean, unit norm."""
    import cv2

    images = np.asarray(images, dtype=np.float32)
    if sigma > 0:
        images = np.stack([cv2.GaussianBlur(im, (0, 0), sigma, borderType=cv2.BORDER_REFLECT) for im in images])
    centred = images - images.mean(axis=(1, 2), keepdims=True)
    norm = np.sqrt(np.sum(centred.astype(np.float64) ** 2, axis=(1, 2, 3)))
    flat = norm <= 1e-5 * np.sqrt(centred[0].size)  # one colour (up to rounding): no structure, a zero vector
    return np.where(flat[:, None, None, None], 0.0, centred / np.maximum(norm, 1e-12)[:, None, None, None]).astype(np.float32)


def photometric_dissimilarity(goal: np.ndarray, views: np.ndarray, sigma: float) -> np.ndarray:
    """P(I_g, I) (V,) of each view (V, H, W, 3) against the goal image (H, W, 3): (1 - ZNCC of the blurred images) / 2.
    A view of one flat colour (no structure to correlate) scores 1/2."""
    return dissimilarity_to_normalised(normalised_blur(np.asarray(goal)[None], sigma)[0], views, sigma)


def dissimilarity_to_normalised(goal_normalised: np.ndarray, views: np.ndarray, sigma: float) -> np.ndarray:
    """P of each view against a goal already through `normalised_blur` (g~_g, (H, W, 3)): a caller comparing many
    batches with one goal prepares it once."""
    v = normalised_blur(views, sigma)
    zncc = np.einsum("vhwc,hwc->v", v.astype(np.float64), np.asarray(goal_normalised, dtype=np.float64))
    return np.clip((1.0 - zncc) / 2.0, 0.0, 1.0)  # (rounding can carry a ZNCC of 1 just past it)
