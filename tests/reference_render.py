"""A plain NumPy float64 3DGS compositor: per pixel, depth sorted, no tiles.

It follows the published definitions (the Inria 3DGS rasteriser, Kerbl et al. 2023, and gsplat's documented
projection), not the renderer's code: EWA projection with the Jacobian at the mean's direction clamped to
1.3 tan(fov/2) (`published_frustum_limits`) and the 0.3 dilation, support d^T conic d <= 9 and alpha >= 1/255,
alpha = min(0.99, o exp(-sigma)), stop before T < 1e-4.
"""

import numpy as np

from beings_warp.scene.gaussians import GaussianScene, quat_to_rotmat
from beings_warp.scene.sh import eval_sh_colour


def published_frustum_limits(camera) -> tuple[float, float, float, float]:
    """(x+, x-, y+, y-) tangent limits of the mean's direction for the EWA Jacobian. The Inria code's computeCov2D:
    limx = 1.3 tan_fovx with tan_fovx = tan(FoVx / 2) = W / (2 f_x), symmetric (its cameras are centred). gsplat's
    projection generalises it to any principal point: lim_x+ = (W - c_x) / f_x + 0.3 tan_fovx, lim_x- = c_x / f_x +
    0.3 tan_fovx (likewise in y), which is 1.3 tan_fovx both ways when c_x = W / 2."""
    fov_x, fov_y = 2.0 * np.arctan(camera.width / (2.0 * camera.fx)), 2.0 * np.arctan(camera.height / (2.0 * camera.fy))  # focal2fov
    tan_fovx, tan_fovy = np.tan(0.5 * fov_x), np.tan(0.5 * fov_y)
    return ((camera.width - camera.cx) / camera.fx + 0.3 * tan_fovx, camera.cx / camera.fx + 0.3 * tan_fovx,
            (camera.height - camera.cy) / camera.fy + 0.3 * tan_fovy, camera.cy / camera.fy + 0.3 * tan_fovy)


def reference_project(scene: GaussianScene, camera, vm: np.ndarray, near=0.2, far=1000.0) -> dict:
    """One view's projection in float64: keep (in front, opaque enough, det > 0), camera depth tz, pixel mean
    (u, v), 2-D covariance (a, b, c) with the 0.3 dilation, its conic, and the SH colour."""
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    means = scene.means.astype(np.float64)
    scales = scene.scales.astype(np.float64)
    opac = scene.opacities.astype(np.float64)
    rot = quat_to_rotmat(scene.quats.astype(np.float64))
    m = rot * scales[:, None, :]
    cov3 = m @ np.swapaxes(m, 1, 2)
    w_rot, w_t = vm[:3, :3], vm[:3, 3]
    t = means @ w_rot.T + w_t
    tz = t[:, 2]
    keep = (tz > near) & (tz <= far) & (opac >= 1 / 255)
    tz_safe = np.where(keep, tz, 1.0)
    x_pos, x_neg, y_pos, y_neg = published_frustum_limits(camera)
    lim_x, lim_y = (x_pos, x_neg), (y_pos, y_neg)
    jx = np.clip(t[:, 0] / tz_safe, -lim_x[1], lim_x[0]) * tz_safe
    jy = np.clip(t[:, 1] / tz_safe, -lim_y[1], lim_y[0]) * tz_safe
    jac = np.zeros((len(means), 2, 3))
    jac[:, 0, 0] = fx / tz_safe
    jac[:, 0, 2] = -fx * jx / tz_safe**2
    jac[:, 1, 1] = fy / tz_safe
    jac[:, 1, 2] = -fy * jy / tz_safe**2
    tm = jac @ w_rot
    cov2 = tm @ cov3 @ np.swapaxes(tm, 1, 2) + 0.3 * np.eye(2)
    a, b, c = cov2[:, 0, 0], cov2[:, 0, 1], cov2[:, 1, 1]
    det = a * c - b * b
    keep &= det > 0
    det_safe = np.where(keep, det, 1.0)
    conic = np.stack([c / det_safe, -b / det_safe, a / det_safe], 1)
    u = fx * t[:, 0] / tz_safe + cx
    v = fy * t[:, 1] / tz_safe + cy
    centre = -w_rot.T @ w_t
    dirs = means - centre
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    colour = eval_sh_colour(scene.sh.astype(np.float64), dirs)
    return dict(keep=keep, tz=tz, u=u, v=v, cov2=(a, b, c), conic=conic, colour=colour, opacity=opac)


def reference_render(scene: GaussianScene, camera, viewmats: np.ndarray, near=0.2, far=1000.0, background=(0, 0, 0)):
    """rgb (V, H, W, 3), alpha (V, H, W), depth (V, H, W) in float64."""
    wd, ht = camera.width, camera.height
    jj, ii = np.meshgrid(np.arange(wd) + 0.5, np.arange(ht) + 0.5)
    px, py = jj.ravel(), ii.ravel()
    bg = np.asarray(background, dtype=np.float64)
    out_rgb, out_a, out_d = [], [], []
    for vm in np.asarray(viewmats, dtype=np.float64):
        pr = reference_project(scene, camera, vm, near, far)
        keep, tz, u, v, conic, colour, opac = (pr[k] for k in ("keep", "tz", "u", "v", "conic", "colour", "opacity"))
        idx = np.flatnonzero(keep)
        idx = idx[np.argsort(tz[idx], kind="stable")]
        trans = np.ones(px.shape)
        done = np.zeros(px.shape, dtype=bool)
        col = np.zeros((px.size, 3))
        dep = np.zeros(px.shape)
        for g in idx:
            dx, dy = px - u[g], py - v[g]
            sigma = 0.5 * (conic[g, 0] * dx * dx + conic[g, 2] * dy * dy) + conic[g, 1] * dx * dy
            alpha = np.minimum(0.99, opac[g] * np.exp(-sigma))
            hit = ~done & (sigma >= 0) & (sigma <= 4.5) & (alpha >= 1 / 255)
            nxt = trans * (1 - alpha)
            stop = hit & (nxt < 1e-4)
            done |= stop
            hit &= ~stop
            wgt = np.where(hit, alpha * trans, 0.0)
            col += wgt[:, None] * colour[g]
            dep += wgt * tz[g]
            trans = np.where(hit, nxt, trans)
        alpha_img = 1 - trans
        rgb = np.minimum(col + trans[:, None] * bg, 1.0)
        depth = np.where(alpha_img > 0, dep / np.where(alpha_img > 0, alpha_img, 1), 0.0)
        out_rgb.append(rgb.reshape(ht, wd, 3))
        out_a.append(alpha_img.reshape(ht, wd))
        out_d.append(depth.reshape(ht, wd))
    return np.stack(out_rgb), np.stack(out_a), np.stack(out_d)
