"""`beings render`: writes the image, and bad input gets one clear line and exit status 2."""

import cv2
import numpy as np
import pytest

pytest.importorskip("tyro")

from beings_warp.cli import main  # noqa: E402
from beings_warp.scene.synthetic import random_scene  # noqa: E402


def test_render_writes_image_and_depth(tmp_path, capsys, one_device):
    ply = random_scene(300, seed=0, sh_degree=1).to_ply(tmp_path / "s.ply")
    out, dep = tmp_path / "img" / "view.png", tmp_path / "depth.png"
    args = ["render", "--scene", str(ply), "--pose", "0", "0", "0", "0.1", "--width", "40", "--height", "30"]
    rc = main(args + ["--fov", "80", "--out", str(out), "--depth-out", str(dep), "--device", one_device])
    assert rc == 0
    img = cv2.imread(str(out))
    assert img.shape == (30, 40, 3) and img.std() > 5
    depth = cv2.imread(str(dep), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.max() > 1000
    assert "wrote" in capsys.readouterr().err


def test_render_default_scene_is_the_test_field(tmp_path, one_device):
    out = tmp_path / "demo.png"
    assert main(["render", "--width", "32", "--height", "24", "--out", str(out), "--device", one_device]) == 0
    assert cv2.imread(str(out)).shape == (24, 32, 3)


def test_render_errors_are_one_line(tmp_path, capsys, one_device):
    bad = tmp_path / "bad.ply"
    bad.write_text("not a ply")
    assert main(["render", "--scene", str(bad), "--out", str(tmp_path / "x.png"), "--device", one_device]) == 2
    err = capsys.readouterr().err
    assert "bad.ply: not a readable PLY" in err and "Traceback" not in err
    assert main(["render", "--fov", "200", "--device", one_device]) == 2
    assert "--fov" in capsys.readouterr().err
    assert main(["render", "--out", str(tmp_path / "noext"), "--device", one_device, "--width", "16", "--height", "16"]) == 2
    assert "suffix" in capsys.readouterr().err
    assert main(["render", "--out", str(tmp_path / "x.xyz"), "--device", one_device]) == 2
    err = capsys.readouterr().err
    assert "x.xyz: OpenCV has no writer for .xyz files" in err and "rendering" not in err  # refused before any work
    assert main(["render", "--depth-out", str(tmp_path / "d.jpg"), "--out", str(tmp_path / "x.png"), "--device", one_device]) == 2
    err = capsys.readouterr().err
    assert "d.jpg: a 16-bit depth image needs one of .png, .tif, .tiff, not .jpg" in err and "rendering" not in err
    assert main(["scene", "render", "--out", str(tmp_path / "g.xyz"), "--device", one_device]) == 2
    assert "g.xyz: OpenCV has no writer" in capsys.readouterr().err
    assert main(["scene", "render", "nope", "--out", str(tmp_path / "made" / "g.png"), "--device", one_device]) == 2
    assert "unknown scene 'nope'" in capsys.readouterr().err and not (tmp_path / "made").exists()
    assert not (tmp_path / "x.png").exists()


def test_run_and_eval_refuse_bad_options_in_one_line(tmp_path, capsys, one_device):
    assert main(["run", "--method", "BEINGS++", "--device", one_device]) == 2
    err = capsys.readouterr().err
    assert "unknown method(s) 'BEINGS++'" in err and "3DGS+BEINGS" in err and "Traceback" not in err
    assert main(["run", "--task", "impossible", "--device", one_device, "--spacing", "0.3"]) == 2
    assert "no task 'impossible'" in capsys.readouterr().err
    assert main(["run", "--save", str(tmp_path / "x.json"), "--device", one_device]) == 2
    assert "give it a .rrd path, got" in capsys.readouterr().err and not (tmp_path / "x.json").exists()
    assert main(["run", "--seed", "-1", "--device", one_device]) == 2
    err = capsys.readouterr().err
    assert "--seed must be a non-negative integer, got -1" in err and "preparing" not in err and "Traceback" not in err
    assert main(["eval", "--methods", "Nope", "--trials", "1", "--out", str(tmp_path / "e"), "--device", one_device]) == 2
    assert "unknown method(s) 'Nope'" in capsys.readouterr().err
    assert main(["eval", "--trials", "0", "--out", str(tmp_path / "e"), "--device", one_device]) == 2
    assert "trials must be positive" in capsys.readouterr().err
    for flag, value in (("--samples", "0"), ("--horizon", "-2"), ("--max-steps", "0")):
        assert main(["eval", "--trials", "1", flag, value, "--out", str(tmp_path / "e"), "--device", one_device]) == 2
        assert f"{flag[2:].replace('-', '_')} must be positive" in capsys.readouterr().err
    assert not (tmp_path / "e").exists()  # a refused option leaves no empty --out folder behind
    for cmd in (["run"], ["eval", "--trials", "1", "--out", str(tmp_path / "e")]):
        assert main([*cmd, "--prediction-voxel", "-0.1", "--device", one_device]) == 2
        err = capsys.readouterr().err
        assert "--prediction-voxel must be 0 (off) or lie in [0.01, 1] m, got -0.1" in err and "Traceback" not in err
        assert main([*cmd, "--prediction-lod", "100", "--device", one_device]) == 2
        assert "--prediction-lod must be 0 (off) or lie in [0.1, 64] pixels, got 100" in capsys.readouterr().err
        assert main([*cmd, "--prediction-lod", "2", "--prediction-voxel", "0.1", "--device", one_device]) == 2
        assert "not both" in capsys.readouterr().err


def test_run_uses_an_explicit_n_and_k_as_given_and_the_devices_defaults_otherwise():
    """`beings run --samples 64 --horizon 8` on a CPU runs 64 x 8 (the config the command builds); an option left
    out takes the device's default (DeviceDefaults), as eval and bench do."""
    import beings_warp.evaluation.bench as bench
    from beings_warp.cli import parse
    from beings_warp.device import DeviceDefaults, resolve_device
    from beings_warp.evaluation.evaluate import SweepConfig, episode_settings

    cpu = resolve_device("cpu")

    def n_k(*flags):
        mpc = parse(["run", "--device", "cpu", *flags]).navigator_config(cpu).mpc
        return mpc.num_samples, mpc.horizon

    assert n_k("--samples", "64", "--horizon", "8") == (64, 8)
    assert n_k() == (32, 5) == (DeviceDefaults.for_device(cpu).samples, DeviceDefaults.for_device(cpu).horizon)
    assert n_k("--samples", "16") == (16, 5) and n_k("--horizon", "8") == (32, 8)
    assert DeviceDefaults.for_device("cuda:0") == DeviceDefaults(samples=64, horizon=8, tile_size=8)
    assert DeviceDefaults.for_device("cpu").tile_size == 16
    sweep = SweepConfig(methods=["3DGS+BEINGS"])
    assert [episode_settings(sweep, True)[k] for k in ("samples", "horizon")] == [32, 5]
    assert [episode_settings(sweep, False)[k] for k in ("samples", "horizon")] == [64, 8]
    assert [episode_settings(SweepConfig(methods=["3DGS+BEINGS"], samples=64, horizon=8), True)[k] for k in ("samples", "horizon")] == [64, 8]
    resolved = bench.BenchConfig(device="cpu", tasks=()).resolved(cpu)
    assert (resolved.samples, resolved.horizons, resolved.tile_size) == ((32,), (5,), 16)


def test_navigator_config_refuses_a_negative_seed_and_garbage_fields():
    from beings_warp.navigation.navigator import NavigatorConfig

    assert NavigatorConfig(seed=3).seed == 3
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match=f"NavigatorConfig.seed must be an integer >= 0, got {bad!r}"):
            NavigatorConfig(seed=bad)
    from beings_warp.navigation.last_mile import LastMileConfig
    from beings_warp.navigation.similarity import VladConfig

    for make, message in ((lambda: NavigatorConfig(belief_cell=float("nan")), "NavigatorConfig.belief_cell must be a finite number > 0, got nan"),
                          (lambda: NavigatorConfig(belief_dims=4), "NavigatorConfig.belief_dims must be 2 .* or 3 .*, got 4"),
                          (lambda: NavigatorConfig(view_width=8), "NavigatorConfig.view_width must be an integer >= 16, got 8"),
                          (lambda: NavigatorConfig(prior_temperature=0.0), "prior_temperature must be a finite number > 0, got 0.0"),
                          (lambda: NavigatorConfig(fast_math=1), "NavigatorConfig.fast_math must be True, False or None .*, got 1"),
                          (lambda: LastMileConfig(margin=-0.1), "LastMileConfig.margin must be a finite number >= 0, got -0.1"),
                          (lambda: VladConfig(words=float("nan")), "VladConfig.words must be an integer >= 1, got nan")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            make()


def test_prediction_defaults():
    from beings_warp.navigation.navigator import PREDICTION_LOD, prediction_for

    assert prediction_for() == {"prediction_voxel": None, "prediction_lod": PREDICTION_LOD}
    assert prediction_for(voxel=0) == {"prediction_voxel": None, "prediction_lod": None}  # 0: the splats as given
    assert prediction_for(lod=0) == {"prediction_voxel": None, "prediction_lod": None}
    assert prediction_for(voxel=0.08) == {"prediction_voxel": 0.08, "prediction_lod": None}
    assert prediction_for(lod=1.5) == {"prediction_voxel": None, "prediction_lod": 1.5}
    with pytest.raises(ValueError, match="not both"):
        prediction_for(voxel=0.1, lod=2)


def test_bench_runs_every_part_and_writes_json(tmp_path, capsys, one_device):
    """`beings bench` on a tiny sweep: a render row (batched and one call per view), an MPC row with its
    stages, one episode; the JSON holds the same figures and the machine; bad options fail in one line."""
    import json

    out = tmp_path / "bench.json"
    argv = ["bench", "--device", one_device, "--views", "4", "--samples", "4", "--horizons", "2", "--tasks", "easy",
            "--repeats", "1", "--loop-views", "2", "--no-gsplat", "--render-lods", "2", "--resolutions", "64x48", "--scenes", "field",
            "--out", str(out)]  # fmt: skip (a GPU's defaults add resolutions and the room)
    assert main(argv) == 0
    printed = capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["info"]["machine"] and data["info"]["warp"]
    assert data["info"]["fast_math"] == (one_device != "cpu")  # our kernels' build: fast math on GPUs
    assert ("our kernels with fast math" if one_device != "cpu" else "our kernels exact") in printed
    import beings_warp.evaluation.bench as bench

    assert bench.BenchConfig().fast_math is None and bench.BenchConfig(exact_math=True).fast_math is False  # --exact-math
    (row,) = data["render"]
    assert row["views"] == 4 and row["ours_ms"] > 0 and row["ours_loop_ms"] > 0 and row["records"] > 0
    # the same views with the 2 px LOD: fewer records, an image close to the full one (not the same)
    assert row["lod2_ms"] > 0 and 0 < row["lod2_records"] < row["records"]
    assert 0 < row["lod2_rgb_mean_abs_diff"] < 0.1 and 20 < row["lod2_psnr_db"] < 100
    assert f"| field | 64x48 | 4 | 2 | {row['lod2_records']} |" in printed
    (step,) = data["mpc"]
    assert (step["N"], step["K"]) == (4, 2) and step["step_ms"] > 0 and step["render_describe_ms"] > 0
    assert data["episodes"][0]["task"] == "easy" and data["episodes"][0]["steps"] > 0
    assert f"| field | {row['splats']} | 64x48 | 4 |" in printed
    assert main(["bench", "--device", one_device, "--resolutions", "1x1"]) == 2
    assert "1x1" in capsys.readouterr().err
    for bad, word in ((["--compositor", "scanline"], "compositor"), (["--tasks", "impossible"], "impossible"), (["--repeats", "0"], "repeats and loop_views must be >= 1, got 0 and 16"),
                      (["--render-lods", "-1"], "bench render_lods: RenderConfig.lod_pixels must be"), (["--views", "0"], "views must be positive integers, got 0"),
                      (["--samples", "-3"], "samples must be positive integers, got -3"), (["--horizons", "5", "0"], "horizons")):  # fmt: skip
        assert main(["bench", "--device", one_device, *bad]) == 2
        captured = capsys.readouterr()
        assert word in captured.err and len(captured.err.strip().splitlines()) == 1, captured.err
        assert "views:" not in captured.out + captured.err  # refused before anything was measured


def test_bench_keeps_what_it_measured_when_interrupted(tmp_path, one_device, monkeypatch):
    """The JSON is rewritten after every row: a run stopped in its MPC part still holds its render rows."""
    import json

    import beings_warp.evaluation.bench as bench

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(bench, "bench_mpc", interrupted)
    out = tmp_path / "bench.json"
    cfg = bench.BenchConfig(device=one_device, views=(4,), samples=(4,), horizons=(2,), tasks=(), repeats=1, loop_views=2, gsplat=False,
                            resolutions=("64x48",), scenes=("field",))
    with pytest.raises(KeyboardInterrupt):
        bench.run(cfg, say=lambda m: None, out=out)
    data = json.loads(out.read_text())
    assert len(data["render"]) == 1 and data["render"][0]["ours_ms"] > 0 and data["mpc"] == []


def test_an_interrupted_run_keeps_its_record_so_far(tmp_path, capsys, one_device, monkeypatch):
    """--json is rewritten after every step: Ctrl-C at the third step leaves the first two steps on disk."""
    import json

    from beings_warp.navigation.navigator import Navigator

    step = Navigator.step
    calls = []

    def interrupted_at_the_third(self, image, pose):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return step(self, image, pose)

    monkeypatch.setattr(Navigator, "step", interrupted_at_the_third)
    out = tmp_path / "runs" / "hard.json"
    argv = ["run", "--task", "hard", "--device", one_device, "--spacing", "0.15", "--samples", "8", "--horizon", "3", "--json", str(out)]
    assert main(argv) == 130
    assert "interrupted" in capsys.readouterr().err
    record = json.loads(out.read_text())
    assert record["complete"] is False and record["steps"] == 2 and len(record["controls"]) == 2 and len(record["poses"]) == 2
    assert record["task"] == "hard" and record["navigation_error"] > 0
    assert [p.name for p in out.parent.iterdir()] == ["hard.json"]  # no temporary file left behind


def test_run_goes_end_to_end_and_says_how_it_renders_the_rollouts(tmp_path, capsys, one_device):
    import json

    out = tmp_path / "episode.json"
    argv = ["run", "--task", "easy", "--device", one_device, "--spacing", "0.15", "--max-steps", "2", "--samples", "8", "--horizon", "3"]
    assert main([*argv, "--json", str(out)]) == 0
    printed = "".join(capsys.readouterr())
    assert "N=8 rollouts x K=3 steps" in printed
    if one_device == "cpu":
        assert "rollouts with the 2.0 px level of detail" in printed
    record = json.loads(out.read_text())
    assert 1 <= record["steps"] <= 2 and record["task"] == "easy" and record["complete"]
    assert main([*argv, "--prediction-voxel", "0.2"]) == 0
    assert "rollouts from splats merged per 0.2 m" in "".join(capsys.readouterr())


def test_scene_commands_list_describe_and_render(tmp_path, capsys, one_device, monkeypatch):
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))
    assert main(["scene", "list"]) == 0
    assert "test-field" in capsys.readouterr().out
    assert main(["scene", "info", "test-field"]) == 0
    info = capsys.readouterr().out
    assert all(task in info for task in ("easy", "medium", "hard"))
    out = tmp_path / "start.png"
    assert main(["scene", "render", "test-field", "--task", "medium", "--view", "start", "--out", str(out), "--device", one_device]) == 0
    assert f"wrote {out}" in capsys.readouterr().err
    img = cv2.imread(str(out))
    assert img is not None and img.std() > 5
    for view, words in (("1 2 3", "--view must be goal, start, frame or 'x y z yaw', got '1 2 3'"), ("nan 0 1 0", "--view must be finite numbers")):
        assert main(["scene", "render", "test-field", "--view", view, "--out", str(tmp_path / "bad.png"), "--device", one_device]) == 2
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert main(["scene", "info", "no-such-scene"]) == 2
    assert "unknown scene 'no-such-scene'" in capsys.readouterr().err
    assert not (tmp_path / "bad.png").exists()


def test_outputs_that_cannot_be_written_are_refused_before_any_work(tmp_path, capsys, one_device):
    blocker = tmp_path / "a-file"
    blocker.write_text("in the way")
    for argv, words in ((["run", "--json", str(blocker / "x.json")], f"--json {blocker / 'x.json'}: {blocker} is a file, not a folder"),
                        (["run", "--save", str(blocker / "sub" / "x.rrd")], f"{blocker} is a file, not a folder"),
                        (["run", "--json", str(tmp_path)], f"--json {tmp_path}: is a folder, not a file"),
                        (["eval", "--trials", "1", "--out", str(blocker)], f"--out {blocker}: {blocker} is a file, not a folder"),
                        (["bench", "--out", str(blocker / "b.json"), "--views", "4", "--tasks"], f"{blocker} is a file, not a folder")):  # fmt: skip
        assert main([*argv, "--device", one_device]) == 2
        captured = capsys.readouterr()
        assert words in captured.err and len(captured.err.strip().splitlines()) == 1, captured.err
        assert "preparing" not in captured.err and "views:" not in captured.err + captured.out
    assert blocker.read_text() == "in the way"
    out = tmp_path / "new" / "deeper" / "e.json"
    assert main(["run", "--json", str(out), "--samples", "0", "--device", one_device]) == 2  # refused later, for --samples
    assert "--samples" in capsys.readouterr().err and not out.exists()


def test_run_takes_a_learned_descriptor(tmp_path, capsys, one_device):
    """`beings run --extractor F.pt2`: the episode's D comes from the exported module (named in the record);
    a file that is no module is refused in one line before any work."""
    import json

    torch = pytest.importorskip("torch")
    torch.manual_seed(int(np.random.default_rng().integers(1 << 30)))
    model = torch.nn.Sequential(torch.nn.Conv2d(3, 16, 5, stride=2), torch.nn.ReLU()).eval()
    program = torch.export.export(model, (torch.rand(2, 3, 48, 64),), dynamic_shapes=({0: torch.export.Dim("views")},))
    path = tmp_path / "descriptor.pt2"
    torch.export.save(program, str(path))
    out = tmp_path / "episode.json"
    argv = ["run", "--task", "easy", "--device", one_device, "--spacing", "0.15", "--max-steps", "2", "--samples", "8", "--horizon", "3"]
    assert main([*argv, "--extractor", str(path), "--json", str(out)]) == 0
    assert f"D from {path}" in "".join(capsys.readouterr())
    record = json.loads(out.read_text())
    assert record["extractor"] == str(path) and record["complete"] and all(0.0 <= d <= 1.0 for d in record["dissimilarity"])
    bad = tmp_path / "bad.pt2"
    bad.write_text("no module")
    assert main([*argv, "--extractor", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"--extractor: {bad}: not a torch.export (.pt2) or TorchScript module" in err and "preparing" not in err and "Traceback" not in err


def test_eval_takes_a_learned_descriptor(tmp_path, capsys, one_device):
    """`beings eval --extractor F.pt2`: every episode's D from the module, named in its row; a resumed sweep without
    it is refused (the table would mix descriptors); a file that is no module is refused before any folder exists."""
    import json

    torch = pytest.importorskip("torch")
    model = torch.nn.Sequential(torch.nn.Conv2d(3, 8, 5, stride=2), torch.nn.ReLU()).eval()
    program = torch.export.export(model, (torch.rand(2, 3, 48, 64),), dynamic_shapes=({0: torch.export.Dim("views")},))
    path = tmp_path / "descriptor.pt2"
    torch.export.save(program, str(path))
    out = tmp_path / "eval"
    argv = ["eval", "--methods", "3DGS+BEINGS", "--tasks", "easy", "--trials", "1", "--device", one_device, "--spacing", "0.15",
            "--max-steps", "2", "--step-budget", "0", "--samples", "8", "--horizon", "3", "--workers", "1", "--out", str(out)]
    assert main([*argv, "--extractor", str(path)]) == 0
    rows = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert len(rows) == 1 and rows[0]["extractor"] == str(path) and all(0.0 <= d <= 1.0 for d in rows[0]["dissimilarity"])
    assert json.loads((out / "sweep.json").read_text())["extractor"] == str(path)
    capsys.readouterr()
    assert main([*argv, "--trials", "2"]) == 2  # the same folder with the VLAD
    assert f"ran with extractor={str(path)!r}, this run would use extractor=None" in capsys.readouterr().err
    bad = tmp_path / "bad.pt2"
    bad.write_text("no module")
    assert main([*argv, "--out", str(tmp_path / "other"), "--extractor", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"--extractor: {bad}: not a torch.export (.pt2) or TorchScript module" in err and "Traceback" not in err
    assert not (tmp_path / "other").exists()


def _in_view(err: str) -> int:
    """The splats `beings render` found in view."""
    import re

    return int(re.search(r"(\d+) splats in view", err).group(1))


def test_render_frames_the_scene_without_a_pose_and_looks_at_a_point(tmp_path, capsys, one_device):
    """No --pose: a camera that sees the whole scene (here a cluster far from the origin, which the old default
    pose missed); --look-at turns a pose that looks away toward the point; a manifest gives its world frame."""
    cluster = random_scene(400, seed=2, lo=(20.0, 30.0, 0.0), hi=(21.0, 31.0, 1.0), scale_range=(0.03, 0.1))
    ply = cluster.to_ply(tmp_path / "cluster.ply")
    size = ["--width", "40", "--height", "30", "--device", one_device]
    assert main(["render", "--scene", str(ply), "--out", str(tmp_path / "frame.png"), *size]) == 0
    err = capsys.readouterr().err
    assert "framing the scene's box (20.0" in err and _in_view(err) == 400
    away = ["--pose", "18", "28", "0.5", "3.14"]  # 2.9 m from the cluster, facing away from it
    assert main(["render", "--scene", str(ply), *away, "--out", str(tmp_path / "away.png"), *size]) == 0
    assert _in_view(capsys.readouterr().err) == 0
    assert main(["render", "--scene", str(ply), *away, "--look-at", "20.5", "30.5", "0.5", "--out", str(tmp_path / "look.png"), *size]) == 0
    err = capsys.readouterr().err
    assert "from pose (18.00 28.00 0.50 3.14) looking at (20.50 30.50 0.50)" in err and _in_view(err) == 400
    manifest = tmp_path / "cluster.toml"  # the PLY moved by world_from_ply: (20.5, 30.5) lands on the world's origin
    manifest.write_text(
        'name = "cluster"\n[ply]\npath = "cluster.ply"\nworld_from_ply = [[1,0,0,-20.5],[0,1,0,-30.5],[0,0,1,0],[0,0,0,1]]\n'
        "[room]\nmin = [-2.0, -2.0, 0.0]\nmax = [2.0, 2.0, 2.0]\n[search]\nmin = [-1.5, -1.5, 0.2]\nmax = [1.5, 1.5, 1.5]\n"
    )
    args = ["--pose", "-2.5", "0", "0.5", "0", "--out", str(tmp_path / "m.png"), *size]
    assert main(["render", "--scene", str(manifest), *args]) == 0
    err = capsys.readouterr().err
    assert "cluster.toml: a scene manifest: rendering its PLY" in err and "in the manifest's world frame (world_from_ply)" in err
    assert "not a readable PLY" not in err and _in_view(err) > 300
    assert main(["render", "--scene", str(ply), *args]) == 0  # the PLY's own frame: nothing there
    assert _in_view(capsys.readouterr().err) == 0
    at = ["render", "--scene", str(ply), "--pose", "20.5", "30.5"]
    assert main([*at, "3", "0", "--look-at", "20.5", "30.5", "3", "--out", str(tmp_path / "x.png"), *size]) == 2
    assert "--look-at (20.50 30.50 3.00) is the camera's own position" in capsys.readouterr().err
    assert main([*at, "4", "0", "--look-at", "20.5", "30.5", "0", "--out", str(tmp_path / "top.png"), *size]) == 0
    assert _in_view(capsys.readouterr().err) > 300  # straight down


def test_scene_render_frames_a_scene_without_tasks_and_looks_at_a_point(tmp_path, capsys, one_device):
    random_scene(400, seed=3, lo=(-1.0, -1.0, 0.0), hi=(1.0, 1.0, 1.0), scale_range=(0.03, 0.1)).to_ply(tmp_path / "obj.ply")
    manifest = tmp_path / "obj.toml"
    manifest.write_text('name = "obj"\n[ply]\npath = "obj.ply"\n[room]\nmin = [-3.0, -3.0, 0.0]\nmax = [3.0, 3.0, 2.0]\n'
                        "[search]\nmin = [-2.5, -2.5, 0.2]\nmax = [2.5, 2.5, 1.5]\n[camera]\nwidth = 40\nheight = 30\n")
    out = tmp_path / "obj.png"
    assert main(["scene", "render", str(manifest), "--out", str(out), "--device", one_device]) == 0  # no tasks: the framing view
    assert "(obj no task, framing the scene's box" in capsys.readouterr().err
    assert (cv2.imread(str(out)) > 0).any(axis=2).mean() > 0.2
    assert main(["scene", "render", str(manifest), "--view", "-2.5 0 0.5 3.14", "--look-at", "0", "0", "0.5", "--out", str(out), "--device", one_device]) == 0
    assert "looking at (0.00 0.00 0.50)" in capsys.readouterr().err
    assert (cv2.imread(str(out)) > 0).any(axis=2).mean() > 0.2
    assert main(["scene", "render", str(manifest), "--view", "goal", "--out", str(out), "--device", one_device]) == 2
    assert "obj has no tasks, so no goal view" in capsys.readouterr().err
