"""The sweep's backends (evaluation/backends.py): the same episode rows from the local pool, from a local Ray (2 CPUs)
and from one process; a worker killed mid-episode with SIGKILL (as the out-of-memory killer would) retried once in a
fresh worker, or recorded failed when it dies twice, with every other episode recorded, within a bounded time; a
worker that cannot start ends the run instead of being restarted forever."""

import json
import signal
import time
import warnings
from collections import deque
from contextlib import contextmanager

import pytest

from beings_warp.evaluation.backends import (
    KILL_HOOK_ENV,
    InProcess,
    KillHook,
    LocalPool,
    RayBackend,
    WorkerSetup,
    WorkerStartError,
    check_address,
    make_backend,
)
from beings_warp.evaluation.evaluate import Sweep, SweepConfig, finished, read_episodes, summaries

RUN_FIELDS = {"wall_seconds", "step_seconds", "backend", "attempts"}  # how a row ran (timings, where, how often), not what happened
VICTIM = ("Semantic+Directly", "easy", 1)  # the job whose worker is killed
BOUND_S = 150  # a sweep that has not ended by then hangs


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="module")
def ray_local():
    """A local Ray of 2 CPUs for the module (the backend joins it instead of starting its own)."""
    ray = pytest.importorskip("ray")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # Ray's note on CUDA_VISIBLE_DEVICES for CPU-only workers
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _config(device: str) -> SweepConfig:
    """4 short episodes: BEINGS itself and a baseline, trials 0 and 1 of the test field's easy task, coarse splats."""
    return SweepConfig(tasks=["easy"], methods=["3DGS+BEINGS", "Semantic+Directly"], trials=2, device=device, samples=8, horizon=2,
                       max_steps=4, step_budget=0.0, spacing=0.3)


def _jobs(cfg: SweepConfig) -> set[tuple]:
    return {(m, t, s) for m in cfg.methods for t in cfg.tasks for s in range(cfg.trials)}


def _episode(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in RUN_FIELDS}


def _by_job(rows: list[dict]) -> dict[tuple, dict]:
    return {(r["method"], r["task"], r["seed"]): r for r in rows}


@contextmanager
def _deadline(seconds: int):
    """Fail (TimeoutError raised in the waiting main loop) where the block is still running after `seconds`."""

    def fire(signum, frame):
        raise TimeoutError(f"still running after {seconds} s: a hang")

    before = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, before)


def _reference_rows(cfg: SweepConfig) -> dict[tuple, dict]:
    """The 4 episodes run one after another in this process with one CPU thread, as a pool worker of 2 has: job -> row."""
    from beings_warp.device import resolve_device

    device = resolve_device(cfg.device)
    rows: list[dict] = []
    InProcess().run_jobs(sorted(_jobs(cfg)), WorkerSetup(cfg, "cpu" if device.is_cpu else str(device), cpu_threads=1), rows.append)
    return _by_job(rows)


@pytest.mark.parametrize("name", ["pool", "ray"])
def test_the_pool_and_ray_record_the_episodes_one_process_does(tmp_path, one_device, name, request):
    if name == "ray":
        request.getfixturevalue("ray_local")
    cfg = _config(one_device)
    want = _reference_rows(cfg)
    assert set(want) == _jobs(cfg) and all(not r.get("failed") for r in want.values())
    out = tmp_path / name
    with _deadline(BOUND_S):
        assert Sweep(cfg, out).run(workers=2, backend=name) == 4
    rows = read_episodes(out)
    got = _by_job(rows)
    assert len(rows) == 4 and set(got) == _jobs(cfg)
    for job, row in got.items():
        assert row["backend"] == name and row["attempts"] == 1 and "failed" not in row
        assert 0 <= row["steps"] <= cfg.max_steps == row["step_limit"] and 0.0 <= row["spc"] <= 1.0 and row["wall_seconds"] > 0
        if one_device == "cpu":  # (a GPU's float atomics may order sums differently from run to run)
            assert _episode(row) == _episode(want[job]), (job, [k for k in row if row[k] != want[job].get(k)])
        else:
            assert {k: row[k] for k in ("scene", "device", "settings")} == {k: want[job][k] for k in ("scene", "device", "settings")}
    assert Sweep(cfg, out).jobs() == []


@pytest.mark.parametrize("name", ["pool", "ray"])
def test_a_worker_killed_mid_episode_is_retried_once_then_recorded_failed(tmp_path, one_device, monkeypatch, name, request):
    if name == "ray":
        request.getfixturevalue("ray_local")
    cfg = _config(one_device)
    out = tmp_path / "eval"

    # the victim's worker dies on both its attempts: every other episode recorded, the victim's row failed with the reason
    monkeypatch.setenv(KILL_HOOK_ENV, json.dumps({"method": VICTIM[0], "task": VICTIM[1], "seed": VICTIM[2], "times": 2}))
    t0 = time.monotonic()
    with _deadline(BOUND_S):
        assert Sweep(cfg, out).run(workers=2, backend=name) == 4
    assert time.monotonic() - t0 < BOUND_S
    rows = read_episodes(out)
    lost = [r for r in rows if r.get("failed")]
    assert len(rows) == 4 and len(lost) == 1, rows
    row = lost[0]
    assert (row["method"], row["task"], row["seed"]) == VICTIM and row["attempts"] == 2 and row["backend"] == name
    assert row["scene"] == "test-field" and row["samples"] == 8 and row["horizon"] == 2 and row["settings"]["spacing"] == 0.3
    assert ("SIGKILL" if name == "pool" else "Ray worker was lost") in row["error"] and "lost 2 times" in row["error"]
    done = _by_job(finished(rows))
    assert set(done) == _jobs(cfg) - {VICTIM} and all(r["attempts"] == 1 for r in done.values())
    assert sum(s.trials for s in summaries(rows).values()) == 3  # the failed row is no episode in the tables

    # a rerun runs the failed job again; its worker dies once: retried in a fresh one, it finishes as a row of its own
    assert Sweep(cfg, out).jobs() == [VICTIM]
    monkeypatch.setenv(KILL_HOOK_ENV, json.dumps({"method": VICTIM[0], "task": VICTIM[1], "seed": VICTIM[2], "times": 1}))
    with _deadline(BOUND_S):
        assert Sweep(cfg, out).run(workers=2, backend=name) == 1
    rows = read_episodes(out)
    again = _by_job(finished(rows))[VICTIM]
    assert len(rows) == 5 and set(_by_job(finished(rows))) == _jobs(cfg) and again["attempts"] == 2 and again["backend"] == name
    assert Sweep(cfg, out).jobs() == []
    if one_device == "cpu":  # the retried episode is the episode: the same as one process runs it
        assert _episode(again)["poses"] == _reference_rows(cfg)[VICTIM]["poses"]


@pytest.mark.parametrize("name", ["pool", "ray"])
def test_a_worker_that_cannot_start_ends_the_run_in_one_error(tmp_path, one_device, name, request):
    if name == "ray":
        request.getfixturevalue("ray_local")
    from dataclasses import replace

    cfg = replace(_config(one_device), extractor=str(tmp_path / "missing.pt2"))  # every worker's init raises
    runner = LocalPool(workers=2) if name == "pool" else RayBackend(workers=2)
    rows: list[dict] = []
    with _deadline(BOUND_S), pytest.raises(WorkerStartError, match="could not start") as err:
        runner.run_jobs(sorted(_jobs(cfg)), WorkerSetup(cfg, one_device), rows.append)
    assert "missing.pt2" in str(err.value) and rows == []


def test_backend_options_and_the_test_hook_are_checked():
    assert isinstance(make_backend("pool", 1, "cpu"), InProcess) and make_backend("pool", 3, "cpu") == LocalPool(3)
    assert make_backend("pool", 0, "cuda:0") == InProcess()  # one worker on a GPU: in this process
    assert make_backend("ray", 0, "cpu", "10.0.0.5:6379") == RayBackend(workers=0, address="10.0.0.5:6379")
    with pytest.raises(ValueError, match="backend must be one of pool, ray, got 'dask'"):
        make_backend("dask", 2, "cpu")
    with pytest.raises(ValueError, match="give --backend ray"):
        make_backend("pool", 2, "cpu", "10.0.0.5:6379")
    with pytest.raises(ValueError, match="workers must be >= 0"):
        make_backend("pool", -1, "cpu")
    for good in ("10.0.0.5:6379", "head.local:6379", "ray://10.0.0.5:10001", "auto"):
        assert check_address(good) == good
    for bad in ("10.0.0.5", ":6379", "head:port", "head:0", "head:70000", ""):
        with pytest.raises(ValueError, match="expected HOST:PORT"):
            check_address(bad)
    assert KillHook.from_env({}) is None
    hook = KillHook.from_env({KILL_HOOK_ENV: json.dumps({"method": "Random", "task": "easy", "seed": 3, "times": 2})})
    assert hook == KillHook(("Random", "easy", 3), 2)
    hook.fire(("Random", "easy", 2), 1)  # another job, or an attempt past `times`: nothing happens
    hook.fire(("Random", "easy", 3), 3)
    for bad in ("kill", "{}", json.dumps({"method": "Random", "task": "easy", "seed": "x"})):
        with pytest.raises(ValueError, match=KILL_HOOK_ENV):
            KillHook.from_env({KILL_HOOK_ENV: bad})


def test_an_episode_that_raises_is_recorded_failed_once_with_its_reason(one_device):
    from dataclasses import replace

    cfg = replace(_config(one_device), methods=["Random"], tasks=["easy"])
    jobs = [("Random", "easy", 0), ("Random", "no-such-task", 1), ("Random", "easy", 1)]  # the middle one raises in the episode
    rows: list[dict] = []
    InProcess().run_jobs(jobs, WorkerSetup(cfg, one_device), rows.append)
    assert [(r["method"], r["task"], r["seed"]) for r in rows] == jobs
    bad = rows[1]
    assert bad["failed"] is True and bad["attempts"] == 1 and bad["backend"] == "in-process"  # raised: not run again
    assert bad["error"].startswith("the episode raised ManifestError") and "no-such-task" in bad["error"] and "Traceback" in bad["traceback"]
    assert bad["scene"] == "test-field" and bad["settings"]["max_steps"] == cfg.max_steps
    assert all("failed" not in r and r["attempts"] == 1 for r in (rows[0], rows[2]))


def test_eval_on_ray_says_which_episode_failed_and_why(tmp_path, capsys, monkeypatch, ray_local):
    from beings_warp import cli

    out = tmp_path / "eval"
    monkeypatch.setenv(KILL_HOOK_ENV, json.dumps({"method": "Random", "task": "easy", "seed": 1, "times": 2}))
    with _deadline(BOUND_S):
        rc = cli.main(["eval", "--methods", "Random", "--tasks", "easy", "--trials", "2", "--samples", "8", "--horizon", "2", "--max-steps", "3",
                       "--spacing", "0.3", "--device", "cpu", "--backend", "ray", "--workers", "2", "--out", str(out)])
    captured = capsys.readouterr()
    text = " ".join((captured.out + captured.err).split())  # (rich wraps long lines)
    assert rc == 0, text
    assert "2 worker(s) on Ray" in text and "seed 1: FAILED after 2 attempt(s): lost 2 times: its Ray worker was lost" in text, text
    assert "1 episode(s) failed" in text
    assert {(r["seed"], bool(r.get("failed"))) for r in read_episodes(out)} == {(0, False), (1, True)}

    for argv, words in ((["--backend", "dask"], "--backend must be one of pool, ray, got 'dask'"),
                        (["--address", "10.0.0.5:6379"], "give --backend ray with it"),
                        (["--backend", "ray", "--address", "10.0.0.5"], "expected HOST:PORT")):
        bad = tmp_path / "refused"
        assert cli.main(["eval", "--trials", "1", "--device", "cpu", "--out", str(bad), *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0] and not bad.exists(), err


def test_a_worker_stays_on_its_instance_and_a_free_worker_takes_one_nobody_is_on():
    from beings_warp.evaluation.backends import _Outcomes

    methods = ("A", "B", "C")
    jobs = [(m, t, s) for s in (0, 1) for t in ("easy", "hard") for m in methods]  # four instances of three jobs
    rows: list[dict] = []
    book = _Outcomes(jobs, WorkerSetup(SweepConfig(), "cpu"), rows.append, "test")
    first, second, third = book.take(), book.take(), book.take()  # three workers start: each on an instance of its own
    assert [j[0][1:] for j in (first, second, third)] == [("easy", 0), ("hard", 0), ("easy", 1)]
    book.result(*first, ("row", {}))
    again = book.take(first[0])  # the first worker's instance has jobs left: it stays
    assert again == (("B", "easy", 0), 1)
    book.result(*second, ("row", {}))
    book.lost(*third, "killed")  # a lost job runs again before anything else
    assert book.take(second[0]) == (third[0], 2)
    book.result(*again, ("row", {}))
    assert book.take(again[0]) == (("C", "easy", 0), 1)
    left = []
    while (item := book.take(("A", "hard", 0))) is not None:
        left.append(item[0])
        book.result(*item, ("row", {}))
    assert sorted(left) == sorted(set(jobs) - {first[0], second[0], third[0], again[0], ("C", "easy", 0)})
    assert left[:2] == [("B", "hard", 0), ("C", "hard", 0)] and book.queue == deque()
    assert len(rows) == 3 + len(left)
