"""GaussianScene: PLY round trip, world transforms, and one clear error per kind of bad input."""

import numpy as np
import pytest
from plyfile import PlyData, PlyElement

from beings_warp import Camera, GaussianScene, Renderer, SceneError, as_view_matrices
from beings_warp.scene.gaussians import quat_to_rotmat, rotmat_to_quat
from beings_warp.scene.sh import eval_sh_colour, rotate_sh
from beings_warp.scene.synthetic import random_scene


def _rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return quat_to_rotmat(q / np.linalg.norm(q))


@pytest.mark.parametrize("sh_degree", [0, 1, 2, 3])
def test_ply_round_trip_is_bit_exact(tmp_path, sh_degree):
    scene = random_scene(257, seed=sh_degree + 100, sh_degree=sh_degree)
    path = scene.to_ply(tmp_path / "a.ply")
    back = GaussianScene.from_ply(path)
    for name in ("means", "log_scales", "quats", "opacity_logits", "sh"):
        np.testing.assert_array_equal(getattr(back, name), getattr(scene, name), err_msg=name)
    assert back.sh_degree == sh_degree and back.num_gaussians == 257
    back.to_ply(tmp_path / "b.ply")
    assert (tmp_path / "a.ply").read_bytes() == (tmp_path / "b.ply").read_bytes()
    assert not list(tmp_path.glob("*.part"))


def test_ply_layout_is_the_standard_one(tmp_path):
    scene = random_scene(5, seed=1, sh_degree=2)
    ply = PlyData.read(str(scene.to_ply(tmp_path / "s.ply")))
    props = [p.name for p in ply["vertex"].properties]
    assert props[:9] == ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    assert props[9:33] == [f"f_rest_{i}" for i in range(24)]
    assert props[33:] == ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    v = ply["vertex"].data
    # channel-major f_rest: all 8 red coefficients first
    np.testing.assert_array_equal(v["f_rest_0"], scene.sh[:, 1, 0])
    np.testing.assert_array_equal(v["f_rest_8"], scene.sh[:, 1, 1])
    np.testing.assert_array_equal(v["f_rest_9"], scene.sh[:, 2, 1])
    # activations: opacity is a logit, scales are logs
    np.testing.assert_allclose(1 / (1 + np.exp(-v["opacity"])), scene.opacities, rtol=1e-6)
    np.testing.assert_allclose(np.exp(v["scale_1"]), scene.scales[:, 1], rtol=1e-6)


def test_quaternions_are_normalised_on_load(tmp_path):
    scene = random_scene(10, seed=2)
    path = scene.to_ply(tmp_path / "s.ply")
    ply = PlyData.read(str(path), mmap=False)
    for i in range(4):
        ply["vertex"].data[f"rot_{i}"] *= 3.5
    ply.write(str(path))
    back = GaussianScene.from_ply(path)
    np.testing.assert_allclose(np.linalg.norm(back.quats, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(back.quats, scene.quats, atol=1e-6)


def test_sh_rotation_preserves_colour_along_rotated_directions():
    rng = np.random.default_rng()
    sh = rng.normal(size=(20, 16, 3))
    r = _rotation(rng)
    d = rng.normal(size=(20, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    np.testing.assert_allclose(eval_sh_colour(rotate_sh(sh, r), d @ r.T), eval_sh_colour(sh, d), atol=1e-9)


def test_rotmat_quat_round_trip():
    rng = np.random.default_rng()
    for _ in range(50):
        r = _rotation(rng)
        np.testing.assert_allclose(quat_to_rotmat(rotmat_to_quat(r)), r, atol=1e-12)


def test_world_from_ply_moves_means_scales_and_rotations(tmp_path):
    rng = np.random.default_rng(3)
    scene = random_scene(50, seed=3, sh_degree=1)
    path = scene.to_ply(tmp_path / "s.ply")
    m = np.eye(4)
    m[:3, :3] = 2.0 * _rotation(rng)
    m[:3, 3] = [1.0, -2.0, 0.5]
    world = GaussianScene.from_ply(path, world_from_ply=m)
    np.testing.assert_allclose(world.means, scene.means @ m[:3, :3].T + m[:3, 3], atol=1e-5)
    np.testing.assert_allclose(world.scales, 2.0 * scene.scales, rtol=1e-5)
    r = m[:3, :3] / 2.0
    np.testing.assert_allclose(quat_to_rotmat(world.quats), r @ quat_to_rotmat(scene.quats), atol=1e-5)


def test_rigidly_moved_scene_renders_the_same_from_the_moved_camera(tmp_path, device):
    """View-dependent colour (SH degree 3) must follow the transform."""
    rng = np.random.default_rng(4)
    scene = random_scene(200, seed=4, sh_degree=3)
    m = np.eye(4)
    m[:3, :3] = _rotation(rng)
    m[:3, 3] = [3.0, 1.0, -1.0]
    moved = GaussianScene.from_ply(scene.to_ply(tmp_path / "s.ply"), world_from_ply=m)
    camera = Camera.from_fov(40, 30, 90.0)
    views = as_view_matrices([[0, 0, 0, 0.0], [0.2, -0.3, 0.1, 0.3]])
    a = Renderer(scene, camera, device=device).render(views).numpy()[0]
    b = Renderer(moved, camera, device=device).render(views @ np.linalg.inv(m)).numpy()[0]
    assert np.abs(a - b).mean() < 1e-4 and np.abs(a - b).max() < 0.02


def test_non_similarity_transform_is_refused(tmp_path):
    path = random_scene(5, seed=0).to_ply(tmp_path / "s.ply")
    with pytest.raises(SceneError, match="shear or anisotropic"):
        GaussianScene.from_ply(path, world_from_ply=np.diag([1.0, 2.0, 1.0, 1.0]))
    with pytest.raises(SceneError, match="determinant"):
        GaussianScene.from_ply(path, world_from_ply=np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(SceneError, match="4x4"):
        GaussianScene.from_ply(path, world_from_ply=np.eye(3))


def test_bounds_and_repr():
    scene = random_scene(100, seed=0, lo=(0, 0, 0), hi=(1, 2, 3))
    lo, hi = scene.bounds()
    assert np.all(lo >= 0) and np.all(hi <= [1, 2, 3]) and np.all(hi - lo > 0.5)
    assert "100 Gaussians" in repr(scene)


# ----------------------------------------------------------------- bad input
def _write_vertices(path, props: dict, count: int | None = None):
    n = count if count is not None else len(next(iter(props.values())))
    table = np.empty(n, dtype=[(k, "f4") for k in props])
    for k, v in props.items():
        table[k] = v
    PlyData([PlyElement.describe(table, "vertex")], text=False).write(str(path))
    return path


def _good_props(n=4, rest=0):
    rng = np.random.default_rng(0)
    props = {k: rng.normal(size=n) for k in ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2"]}
    props.update({f"f_rest_{i}": rng.normal(size=n) for i in range(rest)})
    props["opacity"] = rng.normal(size=n)
    props.update({f"scale_{i}": rng.normal(size=n) - 3 for i in range(3)})
    props.update({f"rot_{i}": rng.normal(size=n) for i in range(4)})
    return props


def test_good_minimal_ply_loads(tmp_path):
    scene = GaussianScene.from_ply(_write_vertices(tmp_path / "ok.ply", _good_props(rest=9)))
    assert scene.sh_degree == 1 and scene.num_gaussians == 4


def test_not_a_ply(tmp_path):
    path = tmp_path / "junk.ply"
    path.write_text("hello, I am not a point cloud\n")
    with pytest.raises(SceneError, match=r"junk\.ply: not a readable PLY"):
        GaussianScene.from_ply(path)


def test_missing_file(tmp_path):
    with pytest.raises(SceneError, match="no such file"):
        GaussianScene.from_ply(tmp_path / "nope.ply")


def test_truncated(tmp_path):
    path = random_scene(100, seed=0).to_ply(tmp_path / "t.ply")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 500])
    with pytest.raises(SceneError, match=r"t\.ply: not a readable PLY"):
        GaussianScene.from_ply(path)


def test_missing_property(tmp_path):
    props = _good_props()
    del props["rot_3"]
    with pytest.raises(SceneError, match=r"lacks properties \['rot_3'\]"):
        GaussianScene.from_ply(_write_vertices(tmp_path / "m.ply", props))


def test_misnamed_property(tmp_path):
    props = _good_props()
    props["scale0"] = props.pop("scale_0")
    with pytest.raises(SceneError, match=r"lacks properties \['scale_0'\]"):
        GaussianScene.from_ply(_write_vertices(tmp_path / "m.ply", props))


def test_f_rest_with_a_gap(tmp_path):
    props = _good_props(rest=9)
    props["f_rest_12"] = props.pop("f_rest_4")
    with pytest.raises(SceneError, match="not f_rest_0..f_rest_8"):
        GaussianScene.from_ply(_write_vertices(tmp_path / "g.ply", props))


def test_f_rest_count_is_no_sh_degree(tmp_path):
    with pytest.raises(SceneError, match="6 f_rest properties is no SH degree"):
        GaussianScene.from_ply(_write_vertices(tmp_path / "d.ply", _good_props(rest=6)))


@pytest.mark.parametrize("value,kind", [(np.nan, "NaN"), (np.inf, "infinite")])
def test_non_finite_values(tmp_path, value, kind):
    props = _good_props()
    props["scale_2"][2] = value
    with pytest.raises(SceneError, match=rf"property 'scale_2' has {kind} values \(1, first at vertex 2\)"):
        GaussianScene.from_ply(_write_vertices(tmp_path / "n.ply", props))


def test_zero_quaternion(tmp_path):
    props = _good_props()
    for i in range(4):
        props[f"rot_{i}"][1] = 0.0
    with pytest.raises(SceneError, match="zero quaternion at Gaussian 1"):
        GaussianScene.from_ply(_write_vertices(tmp_path / "q.ply", props))


def test_empty_scene(tmp_path):
    props = {k: np.zeros(0) for k in _good_props()}
    with pytest.raises(SceneError, match="empty"):
        GaussianScene.from_ply(_write_vertices(tmp_path / "e.ply", props, count=0))


def test_no_vertex_element(tmp_path):
    table = np.zeros(3, dtype=[("a", "f4")])
    path = tmp_path / "f.ply"
    PlyData([PlyElement.describe(table, "face")]).write(str(path))
    with pytest.raises(SceneError, match="no 'vertex' element"):
        GaussianScene.from_ply(path)


def test_bad_arrays_are_refused():
    ok = dict(means=np.zeros((2, 3)), scales=np.ones((2, 3)), quats=[[1, 0, 0, 0]] * 2, opacities=[0.5, 0.5], sh=np.zeros((2, 1, 3)))
    GaussianScene.from_arrays(**ok)
    with pytest.raises(SceneError, match="scales must be > 0"):
        GaussianScene.from_arrays(**{**ok, "scales": -np.ones((2, 3))})
    with pytest.raises(SceneError, match=r"opacities must lie in \(0, 1\)"):
        GaussianScene.from_arrays(**{**ok, "opacities": [0.5, 1.5]})
    with pytest.raises(SceneError, match="sh must have shape"):
        GaussianScene.from_arrays(**{**ok, "sh": np.zeros((2, 5, 3))})
    with pytest.raises(SceneError, match="means has NaN"):
        GaussianScene.from_arrays(**{**ok, "means": [[0, 0, 0], [np.nan, 0, 0]]})
    with pytest.raises(SceneError, match="empty"):
        GaussianScene.from_arrays(np.zeros((0, 3)), np.ones((0, 3)), np.zeros((0, 4)), np.zeros(0), np.zeros((0, 1, 3)))
