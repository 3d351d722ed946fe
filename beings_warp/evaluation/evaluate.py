"""The benchmark sweep: methods x tasks x trials, resumable, in parallel workers, summarised as the paper's table.

    sweep = Sweep(scene="test-field", tasks=["easy"], methods=["3DGS+BEINGS"], trials=50, out=Path("eval"))
    sweep.run(workers=2)          # appends one JSON line per finished episode to out/episodes.jsonl
    write_reports(sweep.out)      # out/table.md, out/table.csv, out/trajectories_<task>.png, out/bars.png

Trial i of every (method, task) runs with seed i, so a row is reproducible
alone and two methods meet the same camera-gap noise. On a split of the room
family (`split="dev"` or `"test"`, beings_warp/scene/rooms.py) trial i is
instance i of the split: its room (generated and built on first use), and the
task of that difficulty in it, with its own start and goal. A finished episode is
written (and fsynced) as one line the moment it ends; a sweep started again
with the same `out` skips every (method, task, seed) already there, and a
line cut off by an interruption is ignored (that episode runs again).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import socket
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

import beings_warp.baselines.methods as method_registry
from beings_warp.atomic import write_text
from beings_warp.evaluation.metrics import PairedComparison, Summary, paired_comparison, summarise
from beings_warp.render.camera import Camera

EPISODES_FILE = "episodes.jsonl"
SWEEP_FILE = "sweep.json"  # the last run's SweepConfig (informative: a resume compares the rows' own settings)
LOCK_FILE = "eval.lock"  # held (flock) by the one eval writing to a folder; holds its pid and host
SETTINGS_KEY = "settings"  # a row's record of every setting that changes its episode (sweep_settings)
ROW_KEYS = ("method", "task", "seed")  # every row, a failed one too
OUTCOME_KEYS = ("success", "steps", "spc", "navigation_error", "collisions")  # a finished episode's, read by the tables
TASKS = ("easy", "medium", "hard")


SPLITS = ("dev", "test")


@dataclass
class SweepConfig:
    scene: str = "test-field"  # the scene of every trial, unless `split` names the room family's split
    split: str | None = None  # "dev" (tuning) or "test" (held out): trial i runs in the split's room i
    tasks: list[str] = field(default_factory=lambda: list(TASKS))
    methods: list[str] = field(default_factory=lambda: list(method_registry.METHODS))
    trials: int = 50
    device: str = "auto"
    samples: int | None = None  # N (None: the device's default, DeviceDefaults)
    horizon: int | None = None  # K (None: the device's default)
    max_steps: int = 50
    # an episode may take max(max_steps, ceil(step_budget x the least steps along its shortest path)) steps
    # (metrics.step_limit; 2 leaves the paper's room at 50 and grows with a large room's long paths); 0: max_steps
    step_budget: float = 2.0
    spacing: float | None = None  # splat spacing override (coarser = faster)
    prediction_voxel: float | None = None  # rollout views from splats merged per voxel (m); 0: off
    prediction_lod: float | None = None  # or with the screen-space LOD (px); 0: off; neither: 2 px
    camera_gap: bool = True
    actuation_noise: bool = True  # every move off its target by a few cm and degrees (sim.ActuationNoise.realistic)
    map_changes: float = 0.0  # share of the trials whose world differs from the map (map_changes.py), spread evenly over the seeds
    # which of a changed trial's drawn changes the world keeps (map_changes.KINDS; fewer: the same draw with the others
    # dropped, `only_kinds`: what each kind costs)
    map_change_kinds: tuple[str, ...] = ("moved", "added", "missing", "floaters")
    extractor: str | None = None  # a learned descriptor's file (TorchExtractor.load) for D in place of the VLAD, every method
    exact_math: bool = False  # the renderer's kernels built exactly on a GPU too (NavigatorConfig.fast_math=False)
    # the goal image taken by another camera than the robot's: (width, height, horizontal fov in degrees), the robot
    # camera's aspect and a field of view no wider than its (sim.check_goal_camera); None: the robot's camera
    goal_camera: tuple[int, int, float] | None = None
    # NavigatorConfig fields set for every episode, by dotted name ({"mpc.goal_weight": 600.0, "epsilon": 0.25}): how
    # the dev split tunes a parameter (`with_overrides`)
    overrides: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        method_registry.check(self.methods)
        if self.trials <= 0:
            raise ValueError(f"trials must be positive, got {self.trials}")
        if not self.tasks:
            raise ValueError("tasks: need at least one")
        for name in ("samples", "horizon"):
            value = getattr(self, name)
            if value is not None and value <= 0:  # (0 would read as "the default" where the sweep picks N and K)
                raise ValueError(f"{name} must be positive (or None: the device's default), got {value}")
        if self.max_steps <= 0:
            raise ValueError(f"max_steps must be positive, got {self.max_steps}")
        if not (math.isfinite(self.step_budget) and 0.0 <= self.step_budget <= 100.0):
            raise ValueError(f"step_budget must lie in [0, 100] (0: max_steps alone), got {self.step_budget}")
        from beings_warp.navigation.navigator import NavigatorConfig

        with_overrides(NavigatorConfig(), self.overrides)  # a bad name or value refused before anything runs
        if self.goal_camera is not None:
            w, h, fov = self.goal_camera
            if not (isinstance(w, int) and isinstance(h, int) and 8 <= w <= 4096 and 8 <= h <= 4096 and math.isfinite(fov) and 10.0 <= fov <= 170.0):
                raise ValueError(f"goal_camera is (width, height, fov): 8-4096 pixels a side and 10-170 degrees, got {self.goal_camera}")
        if not 0.0 <= self.map_changes <= 1.0:
            raise ValueError(f"map_changes is a share of the trials in [0, 1], got {self.map_changes}")
        from beings_warp.evaluation.map_changes import check_kinds

        object.__setattr__(self, "map_change_kinds", check_kinds(self.map_change_kinds, "map_change_kinds"))
        if self.split is not None and self.split not in SPLITS:
            raise ValueError(f"split must be one of {', '.join(SPLITS)} (or None: the scene), got {self.split!r}")

    def changes_map(self, seed: int) -> bool:
        """Whether trial `seed`'s world differs from its map: seeds where floor((seed + 1) f) > floor(seed f), f the
        share `map_changes` (f = 0.3: seeds 3, 6, 9, 13, ...; f = 1: every seed)."""
        f = self.map_changes
        return int((seed + 1) * f + 1e-9) > int(seed * f + 1e-9)

    def scene_of(self, seed: int) -> str:
        """The scene trial `seed` runs in: the split's room `seed` (its manifest written on first use), else `scene`."""
        if self.split is None:
            return self.scene
        from beings_warp.scene.rooms import ensure_rooms

        return str(ensure_rooms(self.split, [seed])[0])


class EpisodeLineWarning(UserWarning):
    """A line of episodes.jsonl that is not an episode row (skipped); the message names the file and line."""


def _row_problem(row: object) -> str | None:
    """Why a parsed line is not an episode row, or None: a JSON object with a str method and task and an int seed >= 0,
    and unless it is a failed episode (`"failed": true`, a lost worker's) the outcome the tables read (OUTCOME_KEYS)."""
    if not isinstance(row, dict):
        return f"not an episode row (a JSON object), got {json.dumps(row)[:40]}"
    failed = row.get("failed") is True
    missing = [k for k in ROW_KEYS + ((), OUTCOME_KEYS)[not failed] if k not in row]
    if missing:
        return f"an episode row without {', '.join(missing)}"
    if not isinstance(row["method"], str) or not isinstance(row["task"], str):
        return f"method and task must be strings, got {row['method']!r} and {row['task']!r}"
    if isinstance(row["seed"], bool) or not isinstance(row["seed"], int) or row["seed"] < 0:
        return f"seed must be an integer >= 0, got {row['seed']!r}"
    if not failed:
        bad = [k for k in OUTCOME_KEYS if isinstance(row[k], str) or not isinstance(row[k], int | float)]
        if bad:
            return f"{', '.join(bad)} must be numbers, got " + ", ".join(repr(row[k]) for k in bad)
    return None


def episode_lines(out: Path, on_bad: Callable[[str], None] | None = None) -> list[tuple[int, dict]]:
    """(line number from 1, row) of every episode row of out/episodes.jsonl. A line that is no row (not JSON, cut
    off by an interruption, not an object, missing keys: `_row_problem`) and a second finished row of one episode
    (method, task, seed, scene) are skipped, each with one message naming the file and line, to `on_bad` (default:
    an EpisodeLineWarning)."""
    path = Path(out) / EPISODES_FILE
    if not path.is_file():
        return []
    text = path.read_bytes().decode("utf-8", errors="replace")
    report = on_bad if on_bad is not None else (lambda msg: warnings.warn(msg, EpisodeLineWarning, stacklevel=3))
    lines = text.split("\n")
    rows, seen = [], {}
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            last = number == len(lines)  # no newline after it: the write was interrupted
            cut = last or (line.lstrip().startswith("{") and not line.rstrip().endswith("}"))  # (an object that stops short, a later run's lines after it)
            why = (("cut off (an interrupted write): its episode runs again" if last else "cut off (an interrupted write)") if cut
                   else f"not JSON ({exc.msg} at column {exc.colno})")
            report(f"{path} line {number}: {why}; skipped")
            continue
        problem = _row_problem(row)
        if problem is not None:
            report(f"{path} line {number}: {problem}; skipped")
            continue
        if row.get("failed") is not True:
            key = (row["method"], row["task"], row["seed"], row.get("scene"))
            if key in seen:
                report(f"{path} line {number}: a second row of {row['method']} {row['task']} seed {row['seed']} (the first on line {seen[key]}); skipped")
                continue
            seen[key] = number
        rows.append((number, row))
    return rows


def with_overrides(config, overrides: dict):
    """`config` (a frozen dataclass such as NavigatorConfig) with the fields named by dotted paths set
    (`{"mpc.goal_weight": 600.0}` replaces config.mpc.goal_weight); each value converted to the field's present type
    (bool, int, float, str), and "none" to None where the field may be None (`arrival_margin=none`); an unknown name,
    a field that is itself a config, or a value of the wrong kind: one ValueError naming it. The configs' own checks
    then run on the result."""
    import typing
    from dataclasses import fields, is_dataclass, replace

    if not isinstance(overrides, dict):
        raise ValueError(f"overrides: expected a mapping of dotted field names to values, got {overrides!r}")

    def set_path(obj, path: list[str], value, name: str):
        known = {f.name for f in fields(obj)}
        if path[0] not in known:
            raise ValueError(f"overrides: {name!r}: {type(obj).__name__} has no field {path[0]!r} (fields: {', '.join(sorted(known))})")
        current = getattr(obj, path[0])
        if len(path) > 1:
            if not is_dataclass(current):
                raise ValueError(f"overrides: {name!r}: {type(obj).__name__}.{path[0]} is not a config with fields")
            return replace(obj, **{path[0]: set_path(current, path[1:], value, name)})
        if is_dataclass(current):
            raise ValueError(f"overrides: {name!r} is a whole config; name one of its fields ({name}.<field>)")
        if str(value).strip().lower() == "none" and type(None) in typing.get_args(typing.get_type_hints(type(obj))[path[0]]):
            return replace(obj, **{path[0]: None})
        return replace(obj, **{path[0]: _converted(value, current, name)})

    for name, value in overrides.items():
        config = set_path(config, str(name).split("."), value, str(name))
    return config


def _converted(value, current, name: str):
    """`value` (a number, bool or its text) as the type of the field's present value `current`."""
    kind = type(current)
    text = str(value).strip().lower()
    try:
        if kind is bool:
            if text not in ("true", "false", "1", "0"):
                raise ValueError
            return text in ("true", "1")
        if kind is int:
            if float(value) != int(float(value)):
                raise ValueError
            return int(float(value))
        if kind is float or current is None:
            return float(value)
        if kind is str:
            return str(value)
    except (TypeError, ValueError):
        raise ValueError(f"overrides: {name!r}: {value!r} is not a {kind.__name__}") from None
    raise ValueError(f"overrides: {name!r}: a {kind.__name__} field cannot be set by name")


def read_episodes(out: Path, on_bad: Callable[[str], None] | None = None) -> list[dict]:
    """Every episode row of out/episodes.jsonl, failed ones (`"failed": true`) included; malformed lines skipped with a
    message each (`episode_lines`)."""
    return [row for _, row in episode_lines(out, on_bad)]


def finished(rows: list[dict]) -> list[dict]:
    """The rows of episodes that ran to their end: not those marked `"failed": true` (a worker lost twice)."""
    return [r for r in rows if r.get("failed") is not True]


def _append(out: Path, row: dict) -> None:
    """Append `row` to out/episodes.jsonl as one fsynced line. A finished row that does not carry its settings gets
    them (row[SETTINGS_KEY]: `row_settings` of its own N, K, rollout views and descriptor, and the running sweep's
    sweep.json, written before its first episode), so a resume can compare every row."""
    if row.get("failed") is not True and not isinstance(row.get(SETTINGS_KEY), dict):
        row = {**row, SETTINGS_KEY: row_settings(row, read_sweep_meta(out))}
    path = Path(out) / EPISODES_FILE
    with open(path, "a+b") as f:
        f.seek(0, os.SEEK_END)
        if f.tell() > 0:  # a line cut off by an interruption: start on a fresh line
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                f.write(b"\n")
        f.write((json.dumps(row) + "\n").encode())
        f.flush()
        os.fsync(f.fileno())


def episode_settings(cfg: SweepConfig, on_cpu: bool) -> dict:
    """What the episodes of this sweep run with on this kind of device: N, K and the rollout views'
    merge or level of detail, and the learned descriptor's file if any (N and K default differently on CPUs and GPUs)."""
    from beings_warp.device import DeviceDefaults
    from beings_warp.navigation.navigator import prediction_for

    defaults = DeviceDefaults.for_device("cpu" if on_cpu else "cuda")
    return {"samples": defaults.samples if cfg.samples is None else cfg.samples,
            "horizon": defaults.horizon if cfg.horizon is None else cfg.horizon,
            **prediction_for(cfg.prediction_voxel, cfg.prediction_lod), "extractor": cfg.extractor}


# SweepConfig fields the episodes depend on
_RESUME_FIELDS = ("scene", "split", "max_steps", "step_budget", "goal_camera", "spacing", "camera_gap", "actuation_noise", "map_changes", "exact_math",
                  "overrides")
_ROW_FIELDS = ("samples", "horizon", "prediction_voxel", "prediction_lod", "extractor", "split")  # settings rows carried before SETTINGS_KEY


def sweep_settings(cfg: SweepConfig, on_cpu: bool) -> dict:
    """Every setting that changes an episode of this sweep on this kind of device: `episode_settings` (N, K, the rollout
    views', the descriptor) and the sweep's scene, split, max_steps, step_budget, goal_camera, spacing, camera_gap, actuation_noise, map_changes
    (the share) and exact_math. Each row records it as row[SETTINGS_KEY]; a resume compares it (`check_resumable`)."""
    settings = {**episode_settings(cfg, on_cpu), **{key: getattr(cfg, key) for key in _RESUME_FIELDS}}
    from beings_warp.evaluation.map_changes import KINDS

    if tuple(cfg.map_change_kinds) != KINDS:  # said only where it is not every kind (rows from before it resume as they were)
        settings["map_change_kinds"] = list(cfg.map_change_kinds)
    return json.loads(json.dumps(settings))  # as a row records it (a tuple reads back as a list)


def read_sweep_meta(out: Path) -> dict:
    """out/sweep.json as a dict; {} where it is missing or damaged (truncated, not an object): it only describes."""
    try:
        meta = json.loads((Path(out) / SWEEP_FILE).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return meta if isinstance(meta, dict) else {}


def write_sweep_meta(cfg: SweepConfig, out: Path) -> Path:
    """out/sweep.json, the sweep's SweepConfig, written atomically (a reader or a run cut short sees a whole file)."""
    return write_text(Path(out) / SWEEP_FILE, json.dumps(asdict(cfg), indent=1))


# Settings added after rows began to record theirs, and what an episode from before them ran with: no step budget
# (max_steps alone) and the robot's own camera for the goal image
_BEFORE_SETTING = {"step_budget": 0.0, "goal_camera": None}


def row_settings(row: dict, meta: dict) -> dict:
    """The settings a row's episode ran with: its own record (row[SETTINGS_KEY]), a setting added since read as what
    episodes ran with before it (`_BEFORE_SETTING`); for a row written before rows carried one, the settings it has at
    its top level (`_ROW_FIELDS`) and, for the rest, what sweep.json (`meta`) says."""
    recorded = row.get(SETTINGS_KEY)
    if isinstance(recorded, dict):
        return {**_BEFORE_SETTING, **recorded}
    return {**{k: meta[k] for k in _RESUME_FIELDS if k in meta}, **{k: row[k] for k in _ROW_FIELDS if k in row}}


def check_resumable(cfg: SweepConfig, out: Path, on_cpu: bool) -> None:
    """Refuse to add episodes to `out` that would run with other settings than the finished rows already there (the
    table would mix them): each row's `row_settings` against `sweep_settings`, one ValueError naming the file, the
    line, the setting and both values. A row that does not say a setting (an old row, sweep.json lost) is refused
    too; failed rows (run again) and a folder without rows (a start that failed) refuse nothing."""
    out = Path(out)
    now = sweep_settings(cfg, on_cpu)
    meta = read_sweep_meta(out)
    for number, row in episode_lines(out, on_bad=lambda msg: None):  # (the malformed lines are reported where rows are counted)
        if row.get("failed") is True:
            continue
        before = row_settings(row, meta)
        what = f"{out / EPISODES_FILE} line {number}: {row['method']} {row['task']} seed {row['seed']}"
        for key, value in now.items():
            if key not in before:
                raise ValueError(f"{what} does not record {key} (a row from before rows kept their settings, and {out / SWEEP_FILE} "
                                 f"does not say it either); use another --out")
            if before[key] != value:
                raise ValueError(f"{what} ran with {key}={before[key]!r}, this run would use {key}={value!r}; use another --out or the same options")


def check_sweep(cfg: SweepConfig) -> None:
    """What the workers will need, checked in the main process before any folder or worker exists (a worker that cannot
    start would only be restarted): the scene's manifest and every task of it (ManifestError naming file and field),
    a split's instance count, the descriptor's file, the goal camera against the robot's."""
    if cfg.split is None:
        from beings_warp.evaluation.catalog import load

        scene = load(cfg.scene, spacing=cfg.spacing)
        for task in cfg.tasks:
            scene.task(task)
    else:
        from beings_warp.scene.rooms import SPLIT_SIZE

        if cfg.trials > SPLIT_SIZE:
            raise ValueError(f"trials: the {cfg.split} split has {SPLIT_SIZE} instances, got {cfg.trials}")
        unknown = [t for t in cfg.tasks if t not in TASKS]
        if unknown:
            raise ValueError(f"tasks: a split's instances have the tasks {', '.join(TASKS)}, got {', '.join(map(repr, unknown))}")
        from beings_warp.scene.manifest import load_manifest
        from beings_warp.scene.rooms import default_folder, room_name

        for seed in range(cfg.trials):  # the rooms already written (a hand edit, a damaged file); the others are generated
            path = default_folder() / f"{room_name(cfg.split, seed)}.toml"
            if path.is_file():
                load_manifest(path)
    if cfg.extractor is not None and not Path(cfg.extractor).is_file():
        raise ValueError(f"extractor: {cfg.extractor}: no such file")
    if cfg.goal_camera is not None:  # against the robot's camera: the scene's, or the room family's
        from beings_warp.evaluation.sim import check_goal_camera
        from beings_warp.scene.rooms import RoomFamilyConfig

        robot = scene.camera if cfg.split is None else Camera.from_fov(*RoomFamilyConfig().camera)
        check_goal_camera(Camera.from_fov(*cfg.goal_camera), robot)


@contextmanager
def sweep_lock(out: Path, say: Callable[[str], None] | None = None) -> Iterator[Path]:
    """Hold out/eval.lock while writing to `out`: one eval a folder (a second would run the same episodes again). The
    lock is an flock (let go by the system when its holder dies, however), the file says the holder's pid and host; held
    by another: ValueError naming that pid; a file left by a holder that died is taken over, saying so to `say`."""
    import fcntl

    path = Path(out) / LOCK_FILE
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 256, 0).decode(errors="replace").split()
            os.close(fd)
            who = f"pid {holder[0]}" + (f" on {holder[1]}" if len(holder) > 1 else "") if holder else "another process"
            raise ValueError(f"{path}: another eval ({who}) is writing to {out}; wait for it to end, or use another --out") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino  # not a file its last holder removed after we opened it
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        before = os.pread(fd, 256, 0).decode(errors="replace").split()
        if before and say is not None:
            say(f"{path}: taking over the stale lock of pid {before[0]}" + (f" on {before[1]}" if len(before) > 1 else "") + " (it no longer holds it)")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {socket.gethostname()}\n".encode(), 0)
        os.fsync(fd)
        yield path
    finally:
        path.unlink(missing_ok=True)  # (removed while held: a waiting opener sees another inode and starts again)
        os.close(fd)


# ------------------------------------------------------------------ workers
_WORKER: dict = {}


def _worker_init(cfg: SweepConfig, device: str, cpu_threads: int | None) -> None:
    import warp as wp

    wp.config.quiet = True

    extractor = None
    if cfg.extractor is not None:  # loaded once a worker
        from beings_warp.navigation.similarity import TorchExtractor

        extractor = TorchExtractor.load(cfg.extractor, device)
    _WORKER.update(cfg=cfg, device=device, fields={}, changes={}, cpu_threads=cpu_threads, extractor=extractor)


def _worker_field(cfg: SweepConfig, seed: int):
    """The trial's FieldScene, loaded once a worker (the last few kept: a split's rooms come one after another)."""
    from beings_warp.evaluation.catalog import load

    name = cfg.scene_of(seed)
    fields: dict = _WORKER["fields"]
    if name not in fields:
        if len(fields) >= 2:
            fields.pop(next(iter(fields)))
        fields[name] = load(name, spacing=cfg.spacing)
    return fields[name]


def _run_one(job: tuple[str, str, int]) -> dict:
    from beings_warp.evaluation.sim import ActuationNoise, CameraGap, run_episode
    from beings_warp.navigation.mpc import MPCConfig
    from beings_warp.navigation.navigator import NavigatorConfig

    method, task, seed = job
    cfg: SweepConfig = _WORKER["cfg"]
    device = _WORKER["device"]
    run = episode_settings(cfg, device == "cpu")
    n, k = run["samples"], run["horizon"]
    nav_cfg = NavigatorConfig(
        mpc=MPCConfig(num_samples=n, horizon=k), cpu_threads=_WORKER["cpu_threads"],
        prediction_voxel=run["prediction_voxel"], prediction_lod=run["prediction_lod"], fast_math=False if cfg.exact_math else None,
    )  # workers share the cores
    nav_cfg = with_overrides(nav_cfg, cfg.overrides)
    t0 = time.perf_counter()
    field = _worker_field(cfg, seed)
    goal_camera = None if cfg.goal_camera is None else Camera.from_fov(int(cfg.goal_camera[0]), int(cfg.goal_camera[1]), float(cfg.goal_camera[2]))
    changes = None
    if cfg.changes_map(seed):  # drawn once a worker per instance (the draw builds and checks its worlds)
        from beings_warp.evaluation.map_changes import draw_changes, only_kinds

        drawn: dict = _WORKER["changes"]
        key = (field.name, task, seed)
        if key not in drawn:
            drawn[key] = draw_changes(field, task, seed)
        changes = only_kinds(drawn[key], cfg.map_change_kinds, field, task)
    rec = run_episode(
        field, task, nav_cfg, device=device, seed=seed, max_steps=cfg.max_steps, step_budget=cfg.step_budget, goal_camera=goal_camera,
        camera_gap=CameraGap.realistic() if cfg.camera_gap else CameraGap(), method=method, extractor=_WORKER["extractor"],
        actuation=ActuationNoise.realistic() if cfg.actuation_noise else ActuationNoise(), map_changes=changes,
    )
    row = rec.to_dict()
    row.pop("config", None)
    row.update(
        method=method, task=task, seed=seed, device=device, wall_seconds=time.perf_counter() - t0, samples=n, horizon=k,
        prediction_voxel=nav_cfg.prediction_voxel, prediction_lod=nav_cfg.prediction_lod, split=cfg.split,
    )
    row[SETTINGS_KEY] = sweep_settings(cfg, device == "cpu")  # every setting that changes the episode (a resume compares it)
    return row


class Sweep:
    """A methods x tasks x trials matrix writing to `out`."""

    def __init__(self, config: SweepConfig, out: Path) -> None:
        self.config = config
        self.out = Path(out)

    def jobs(self) -> list[tuple[str, str, int]]:
        """Every (method, task, seed) not yet finished in out/episodes.jsonl (a failed row's episode runs again), hard
        tasks first (they take longest)."""
        done = {(r["method"], r["task"], int(r["seed"])) for r in finished(read_episodes(self.out))}
        order = {t: i for i, t in enumerate(("hard", "medium", "easy"))}
        todo = [(m, t, s) for t in self.config.tasks for m in self.config.methods for s in range(self.config.trials)]
        todo = [j for j in todo if j not in done]
        if self.config.split is not None:  # a split's rooms one after another, so a worker builds each once
            return sorted(todo, key=lambda j: (j[2], order.get(j[1], 3), self.config.methods.index(j[0])))
        return sorted(todo, key=lambda j: (order.get(j[1], 3), j[2], self.config.methods.index(j[0])))

    def run(self, workers: int = 1, on_result=None, backend: str = "pool", address: str | None = None) -> int:
        """Run the missing episodes on `backend` (backends.py): "pool", `workers` processes of this machine (1: here, in this
        process; 0: one per core on a CPU device, one on a GPU), or "ray", `workers` Ray actors (0: one per CPU or GPU of
        the cluster) on a local Ray or the cluster at `address`. Each job's row is appended to out/episodes.jsonl as it
        ends and passed to on_result(row, total); a job whose worker was lost twice, or whose episode raised, gets a row
        marked `"failed": true` with the reason. Returns how many jobs ran."""
        from beings_warp.device import resolve_device
        from beings_warp.evaluation.backends import KillHook, WorkerSetup, make_backend

        device = resolve_device(self.config.device)
        dev = "cpu" if device.is_cpu else str(device)
        runner = make_backend(backend, workers, dev, address)  # a bad backend or address refused before any folder
        setup = WorkerSetup(self.config, dev, kill_hook=KillHook.from_env())
        check_resumable(self.config, self.out, device.is_cpu)
        self.out.mkdir(parents=True, exist_ok=True)
        write_sweep_meta(self.config, self.out)
        todo = self.jobs()
        if self.config.split is not None and todo:  # the rooms' manifests written here, before any worker reads one
            from beings_warp.scene.rooms import ensure_rooms

            ensure_rooms(self.config.split, sorted({seed for _, _, seed in todo}))
        if not todo:
            return 0

        def on_row(row: dict) -> None:
            _append(self.out, row)
            if on_result:
                on_result(row, len(todo))

        runner.run_jobs(todo, setup, on_row)
        return len(todo)


# ------------------------------------------------------------------ reports
def summaries(rows: list[dict]) -> dict[tuple[str, str], Summary]:
    """(method, task) -> Summary of its finished episodes (rows marked failed are no episodes: `finished`)."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in finished(rows):
        groups.setdefault((r["method"], r["task"]), []).append(r)
    return {k: summarise(v) for k, v in groups.items()}


def _fmt(x, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


REFERENCE_METHOD = "3DGS+BEINGS"  # the paired comparisons' row


def _tasks_and_methods(s: dict) -> tuple[list[str], list[str]]:
    tasks = [t for t in TASKS if any(k[1] == t for k in s)] + sorted({k[1] for k in s} - set(TASKS))
    methods = [m for m in method_registry.METHODS if any(k[0] == m for k in s)] + sorted({k[0] for k in s} - set(method_registry.METHODS))
    return tasks, methods


def instance_key(row: dict) -> tuple:
    """What makes two methods' episodes the same trial: the scene, the task and the trial's seed."""
    return row.get("scene", ""), row["task"], int(row["seed"])


def paired_comparisons(rows: list[dict], reference: str = REFERENCE_METHOD) -> dict[tuple[str, str], PairedComparison]:
    """(method, task) -> `reference` against that method on the instances both ran (per instance SPC, failures 0)."""
    spc: dict[tuple[str, str], dict] = {}
    for r in finished(rows):
        spc.setdefault((r["method"], r["task"]), {})[instance_key(r)] = float(r["spc"])
    return {(m, t): paired_comparison(spc[(reference, t)], values)
            for (m, t), values in spc.items() if m != reference and (reference, t) in spc}


def table_markdown(rows: list[dict], reference: str = REFERENCE_METHOD) -> str:
    """The paper's layout, one row per method, per task: SR (%) with its 95 % Wilson interval, the mean / median
    steps over successes, SPC over all trials, NE (mean ± std, m) and collisions per episode; then `reference`
    against every other row on the same instances: wins / losses / ties of SPC and the sign test's p."""
    s = summaries(rows)
    tasks, order = _tasks_and_methods(s)
    head = "| method | " + " | ".join(f"{t} SR % [95 % CI] | {t} steps mean / median | {t} SPC | {t} NE m | {t} coll." for t in tasks) + " | trials |"
    lines = [head, "|" + "---|" * (2 + 5 * len(tasks))]
    for m in order:
        cells, trials = [], set()
        for t in tasks:
            x = s.get((m, t))
            if x is None:
                cells += ["-"] * 5
                continue
            trials.add(x.trials)
            cells += [f"{x.sr:.0f} [{x.sr_low:.0f}-{x.sr_high:.0f}]", f"{_fmt(x.steps_success_mean, 1)} / {_fmt(x.steps_success_median, 0)}",
                      _fmt(x.spc_all), f"{_fmt(x.ne_mean)} ± {_fmt(x.ne_std)}", _fmt(x.collisions)]
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {'/'.join(str(n) for n in sorted(trials))} |")
    pairs = paired_comparisons(rows, reference)
    if pairs:
        lines += ["", (f"{reference} against each row on the same instances (scene, task, seed): wins / losses / ties of SPC "
                       "(a failure counts 0), and the two-sided sign test's p."), "",
                  "| method | " + " | ".join(f"{t} W / L / T | {t} p" for t in tasks) + " |", "|" + "---|" * (1 + 2 * len(tasks))]
        for m in order:
            if m == reference:
                continue
            cells = []
            for t in tasks:
                c = pairs.get((m, t))
                cells += ["-", "-"] if c is None else [f"{c.wins} / {c.losses} / {c.ties}", f"{c.p_value:.3g}"]
            lines.append(f"| {m} | " + " | ".join(cells) + " |")
    done = {(r["method"], r["task"], r["seed"], r.get("scene")) for r in finished(rows)}
    lost = [r for r in rows if r.get("failed") is True and (r["method"], r["task"], r["seed"], r.get("scene")) not in done]
    if lost:
        lines += ["", f"{len(lost)} episode(s) failed to run (a worker lost twice, or the episode raised) and are not counted: "
                  + "; ".join(f"{r['method']} {r['task']} seed {r['seed']}: {r.get('error', 'no reason given')}" for r in lost[:10])
                  + (f"; and {len(lost) - 10} more" if len(lost) > 10 else "")]
    return "\n".join(lines) + "\n"


def write_reports(out: Path) -> dict[str, Path]:
    """table.md, table.csv, trajectories_<task>.png and bars.png from the finished rows of out/episodes.jsonl, each
    written atomically (a reader, or a run cut short, sees the old file or the new one)."""
    from beings_warp.evaluation.catalog import load
    from beings_warp.evaluation.figures import bars_figure, trajectories_figure
    from beings_warp.render.images import save_image

    out = Path(out)
    every = read_episodes(out)
    rows = finished(every)
    if not rows:
        raise ValueError(f"{out / EPISODES_FILE}: no finished episodes to report")
    written = {}
    written["table.md"] = write_text(out / "table.md", table_markdown(every))
    with io.StringIO(newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "task", "trials", "SR", "SR_low95", "SR_high95", "NS", "steps_success_mean", "steps_success_median",
                    "SPC_success", "SPC_all", "NE_mean", "NE_std", "collisions", "mean_steps"])
        for (m, t), x in sorted(summaries(rows).items()):
            w.writerow([m, t, x.trials, x.sr, x.sr_low, x.sr_high, x.ns, x.steps_success_mean, x.steps_success_median,
                        x.spc_success, x.spc_all, x.ne_mean, x.ne_std, x.collisions, x.mean_steps])
        written["table.csv"] = write_text(out / "table.csv", f.getvalue())
    meta = {**row_settings(rows[0], {}), **read_sweep_meta(out)}  # (sweep.json lost: the rows say the scene and split)
    tasks = sorted({r["task"] for r in rows}) if meta.get("split") is None else []  # (a split's trials have a room each)
    field_scene = load(meta.get("scene", "test-field")) if tasks else None
    for task in tasks:
        path = out / f"trajectories_{task}.png"
        save_image(path, trajectories_figure(field_scene, task, [r for r in rows if r["task"] == task]))
        written[path.name] = path
    path = out / "bars.png"
    save_image(path, bars_figure(summaries(rows), [m for m in method_registry.METHODS if any(r["method"] == m for r in rows)]))
    written["bars.png"] = path
    return written
