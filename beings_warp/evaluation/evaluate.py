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
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

import beings_warp.baselines.methods as method_registry
from beings_warp.evaluation.metrics import PairedComparison, Summary, paired_comparison, summarise

EPISODES_FILE = "episodes.jsonl"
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
    spacing: float | None = None  # splat spacing override (coarser = faster)
    prediction_voxel: float | None = None  # rollout views from splats merged per voxel (m); 0: off
    prediction_lod: float | None = None  # or with the screen-space LOD (px); 0: off; neither: 2 px
    camera_gap: bool = True
    actuation_noise: bool = True  # every move off its target by a few cm and degrees (sim.ActuationNoise.realistic)
    map_changes: float = 0.0  # share of the trials whose world differs from the map (map_changes.py), spread evenly over the seeds
    extractor: str | None = None  # a learned descriptor's file (TorchExtractor.load) for D in place of the VLAD, every method
    exact_math: bool = False  # the renderer's kernels built exactly on a GPU too (NavigatorConfig.fast_math=False)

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
        if not 0.0 <= self.map_changes <= 1.0:
            raise ValueError(f"map_changes is a share of the trials in [0, 1], got {self.map_changes}")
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


def read_episodes(out: Path) -> list[dict]:
    """Every complete line of out/episodes.jsonl (a cut-off last line is skipped)."""
    path = Path(out) / EPISODES_FILE
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def _append(out: Path, row: dict) -> None:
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


_RESUME_FIELDS = ("scene", "split", "max_steps", "spacing", "camera_gap", "actuation_noise", "map_changes", "exact_math")  # sweep.json fields the episodes depend on


def check_resumable(cfg: SweepConfig, out: Path, on_cpu: bool) -> None:
    """Refuse to add episodes to `out` that would run with other settings than the ones already there
    (the table would mix them): one ValueError naming the folder, the setting and both values."""
    out = Path(out)
    meta = out / "sweep.json"
    if meta.is_file():
        try:
            before = json.loads(meta.read_text())
        except json.JSONDecodeError:
            before = {}
        for key in _RESUME_FIELDS:
            if key in before and before[key] != getattr(cfg, key):
                raise ValueError(f"{meta}: its episodes ran with {key}={before[key]!r}, this run asks {key}={getattr(cfg, key)!r}; "
                                 "use another --out or the same options")
    now = episode_settings(cfg, on_cpu)
    for row in read_episodes(out):
        for key, value in now.items():
            if row.get(key) != value:
                raise ValueError(f"{out / EPISODES_FILE}: {row['method']} {row['task']} seed {row['seed']} ran with {key}={row.get(key)!r}, "
                                 f"this run would use {key}={value!r}; use another --out or the same options")


# ------------------------------------------------------------------ workers
_WORKER: dict = {}


def _worker_init(cfg: SweepConfig, device: str, cpu_threads: int | None) -> None:
    import warp as wp

    wp.config.quiet = True

    extractor = None
    if cfg.extractor is not None:  # loaded once a worker
        from beings_warp.navigation.similarity import TorchExtractor

        extractor = TorchExtractor.load(cfg.extractor, device)
    _WORKER.update(cfg=cfg, device=device, fields={}, cpu_threads=cpu_threads, extractor=extractor)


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
    t0 = time.perf_counter()
    field = _worker_field(cfg, seed)
    changes = None
    if cfg.changes_map(seed):
        from beings_warp.evaluation.map_changes import draw_changes

        changes = draw_changes(field, task, seed)
    rec = run_episode(
        field, task, nav_cfg, device=device, seed=seed, max_steps=cfg.max_steps,
        camera_gap=CameraGap.realistic() if cfg.camera_gap else CameraGap(), method=method, extractor=_WORKER["extractor"],
        actuation=ActuationNoise.realistic() if cfg.actuation_noise else ActuationNoise(), map_changes=changes,
    )
    row = rec.to_dict()
    row.pop("config", None)
    row.update(
        method=method, task=task, seed=seed, device=device, wall_seconds=time.perf_counter() - t0, samples=n, horizon=k,
        prediction_voxel=nav_cfg.prediction_voxel, prediction_lod=nav_cfg.prediction_lod, split=cfg.split,
    )
    return row


class Sweep:
    """A methods x tasks x trials matrix writing to `out`."""

    def __init__(self, config: SweepConfig, out: Path) -> None:
        self.config = config
        self.out = Path(out)

    def jobs(self) -> list[tuple[str, str, int]]:
        """Every (method, task, seed) not yet in out/episodes.jsonl, hard tasks first (they take longest)."""
        done = {(r["method"], r["task"], int(r["seed"])) for r in read_episodes(self.out)}
        order = {t: i for i, t in enumerate(("hard", "medium", "easy"))}
        todo = [(m, t, s) for t in self.config.tasks for m in self.config.methods for s in range(self.config.trials)]
        todo = [j for j in todo if j not in done]
        if self.config.split is not None:  # a split's rooms one after another, so a worker builds each once
            return sorted(todo, key=lambda j: (j[2], order.get(j[1], 3), self.config.methods.index(j[0])))
        return sorted(todo, key=lambda j: (order.get(j[1], 3), j[2], self.config.methods.index(j[0])))

    def run(self, workers: int = 1, on_result=None) -> int:
        """Run the missing episodes (one process per worker); returns how many ran."""
        from beings_warp.device import resolve_device

        device = resolve_device(self.config.device)
        check_resumable(self.config, self.out, device.is_cpu)
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "sweep.json").write_text(json.dumps(asdict(self.config), indent=1))
        todo = self.jobs()
        if self.config.split is not None and todo:  # the rooms' manifests written here, before any worker reads one
            from beings_warp.scene.rooms import ensure_rooms

            ensure_rooms(self.config.split, sorted({seed for _, _, seed in todo}))
        if not todo:
            return 0
        dev = "cpu" if device.is_cpu else str(device)
        workers = max(1, min(workers, len(todo)))
        threads = max(1, (os.cpu_count() or 1) // workers) if device.is_cpu else None
        if workers == 1:
            _worker_init(self.config, dev, threads)
            for job in todo:
                row = _run_one(job)
                _append(self.out, row)
                if on_result:
                    on_result(row, len(todo))
            return len(todo)
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with ctx.Pool(workers, initializer=_worker_init, initargs=(self.config, dev, threads)) as pool:
            for row in pool.imap_unordered(_run_one, todo):
                _append(self.out, row)
                if on_result:
                    on_result(row, len(todo))
        return len(todo)


# ------------------------------------------------------------------ reports
def summaries(rows: list[dict]) -> dict[tuple[str, str], Summary]:
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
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
    for r in rows:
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
        lines += ["", f"{reference} against each row on the same instances (scene, task, seed): wins / losses / ties of SPC "
                  "(a failure counts 0), and the two-sided sign test's p.", "",
                  "| method | " + " | ".join(f"{t} W / L / T | {t} p" for t in tasks) + " |", "|" + "---|" * (1 + 2 * len(tasks))]
        for m in order:
            if m == reference:
                continue
            cells = []
            for t in tasks:
                c = pairs.get((m, t))
                cells += ["-", "-"] if c is None else [f"{c.wins} / {c.losses} / {c.ties}", f"{c.p_value:.3g}"]
            lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_reports(out: Path) -> dict[str, Path]:
    """table.md, table.csv, trajectories_<task>.png and bars.png from out/episodes.jsonl."""
    from beings_warp.evaluation.catalog import load
    from beings_warp.evaluation.figures import bars_figure, trajectories_figure
    from beings_warp.render.images import save_image

    out = Path(out)
    rows = read_episodes(out)
    if not rows:
        raise ValueError(f"{out / EPISODES_FILE}: no finished episodes to report")
    written = {}
    md = out / "table.md"
    md.write_text(table_markdown(rows))
    written["table.md"] = md
    csv_path = out / "table.csv"
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "task", "trials", "SR", "SR_low95", "SR_high95", "NS", "steps_success_mean", "steps_success_median",
                    "SPC_success", "SPC_all", "NE_mean", "NE_std", "collisions", "mean_steps"])
        for (m, t), x in sorted(summaries(rows).items()):
            w.writerow([m, t, x.trials, x.sr, x.sr_low, x.sr_high, x.ns, x.steps_success_mean, x.steps_success_median,
                        x.spc_success, x.spc_all, x.ne_mean, x.ne_std, x.collisions, x.mean_steps])
    written["table.csv"] = csv_path
    meta = json.loads((out / "sweep.json").read_text()) if (out / "sweep.json").is_file() else {}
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
