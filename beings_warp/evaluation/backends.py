"""Where a sweep's episodes run: the executors `Sweep.run` hands its jobs to, behind one interface.

    backend.run_jobs(jobs, setup, on_row)   # on_row(row) once per job, in the order they finish

`InProcess` runs them one after another here; `LocalPool` in worker processes of this machine (spawned,
each loading the scene, renderer and caches once); `RayBackend` as calls on Ray actors (one actor per
worker, holding the same, built once), on a local Ray this process starts or on a cluster at HOST:PORT.

A worker lost in the middle of an episode (its process killed by a signal, as the out-of-memory killer does,
or a Ray actor gone with its node) is noticed at once, never waited on: the episode runs again once, in a
fresh worker, and if that one is lost too the job's row says so: `"failed": true`, `"error": "<reason>"`,
with the job's method, task, seed, scene and settings (`failed_row`). An exception raised by the episode
itself is recorded the same way (without a retry: it would raise again). Failed rows are no episodes
(`evaluate.finished` leaves them out): the tables do not count them and a sweep started again runs those
jobs again.

A worker that cannot start (its init raises, or two fresh workers in a row die before their first
episode) ends the run with `WorkerStartError` rather than starting workers forever.
"""

from __future__ import annotations

import json
import os
import signal
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from beings_warp.evaluation.evaluate import SweepConfig

Job = tuple[str, str, int]  # (method, task, seed)
MAX_ATTEMPTS = 2  # a lost episode runs once more, then is recorded failed
BACKENDS = ("pool", "ray")
KILL_HOOK_ENV = "BEINGS_WARP_TEST_KILL_EPISODE"  # test-only: see KillHook


class WorkerStartError(RuntimeError):
    """No worker could be started (its init raised, or fresh workers die before their first episode)."""


@dataclass(frozen=True)
class KillHook:
    """Test-only fault: the worker running `job` kills its own process with SIGKILL (as the OOM killer would) on the
    job's first `times` attempts. Set only through $BEINGS_WARP_TEST_KILL_EPISODE, a JSON object
    {"method": ..., "task": ..., "seed": ..., "times": ...}; never applied in the sweep's own process."""

    job: Job
    times: int = 1

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None) -> KillHook | None:
        text = (os.environ if environ is None else environ).get(KILL_HOOK_ENV)
        if not text:
            return None
        try:
            d = json.loads(text)
            hook = cls((str(d["method"]), str(d["task"]), int(d["seed"])), int(d.get("times", 1)))
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"${KILL_HOOK_ENV}: expected a JSON object with method, task, seed and times, got {text!r} ({exc})") from None
        return hook

    def fire(self, job: Job, attempt: int) -> None:
        """Kill this process if `job`'s attempt `attempt` (1, 2, ...) is one of the first `times` of `self.job`."""
        if tuple(job) == self.job and attempt <= self.times:
            os.kill(os.getpid(), signal.SIGKILL)


@dataclass(frozen=True)
class WorkerSetup:
    """What every worker is started with: the sweep's config, the Warp device its episodes run on, the CPU threads
    a worker's kernels use (None: the backend's share of the cores) and the test-only `KillHook`."""

    config: SweepConfig
    device: str
    cpu_threads: int | None = None
    kill_hook: KillHook | None = None


class Backend(Protocol):
    """An executor of a sweep's jobs."""

    name: str

    def run_jobs(self, jobs: Sequence[Job], setup: WorkerSetup, on_row: Callable[[dict], None]) -> None:
        """Run every job; call on_row(row) in this process once per job (an episode's row or a `failed_row`)."""
        ...


def instance_of(job: Job) -> tuple[str, int]:
    """The instance a job runs on: its (task, seed), i.e. room `seed` of a split (or the scene) and the task's start and
    goal; the methods' jobs of one instance share the worker's caches of it."""
    return (job[1], int(job[2]))


def failed_row(job: Job, setup: WorkerSetup, reason: str, attempts: int, backend: str) -> dict:
    """The row of a job that produced no episode: its method, task, seed, scene and split, the device and the settings an
    episode's row records (`episode_settings`, and `sweep_settings` under SETTINGS_KEY), `failed: true`, the reason, and
    how many times it ran."""
    from beings_warp.evaluation.evaluate import SETTINGS_KEY, episode_settings, sweep_settings

    method, task, seed = job
    cfg = setup.config
    on_cpu = setup.device == "cpu"
    return {"method": method, "task": task, "seed": int(seed), "scene": _scene_name(cfg, int(seed)), "split": cfg.split, "device": setup.device,
            **episode_settings(cfg, on_cpu), SETTINGS_KEY: sweep_settings(cfg, on_cpu), "failed": True, "error": reason, "attempts": attempts,
            "backend": backend}


def _scene_name(cfg: SweepConfig, seed: int) -> str:
    """The name episodes of trial `seed` record as their scene (the manifest's name), read without building the scene."""
    from beings_warp.evaluation.catalog import load_manifest, manifest_path

    where = cfg.scene_of(seed)
    try:
        return load_manifest(manifest_path(where)).name
    except (OSError, ValueError):
        return str(where)


def _reason(exc: BaseException) -> str:
    """One line for an exception: its type and message."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def _exit_reason(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"its worker process was killed by {name}" + (" (as the out-of-memory killer does)" if name == "SIGKILL" else "")
    return f"its worker process exited with code {exitcode}"


def _attempt(job: Job, attempt: int, hook: KillHook | None) -> tuple:
    """Run one job in a worker: ("row", row) or ("error", reason, traceback)."""
    from beings_warp.evaluation.evaluate import _run_one

    if hook is not None:
        hook.fire(job, attempt)
    try:
        return ("row", _run_one(tuple(job)))
    except Exception as exc:  # noqa: BLE001 - recorded as a failed row; KeyboardInterrupt and SystemExit end the worker
        return ("error", _reason(exc), traceback.format_exc())


class _Outcomes:
    """The bookkeeping every backend shares: which job runs again, which becomes a row, which a failed row."""

    def __init__(self, jobs: Sequence[Job], setup: WorkerSetup, on_row: Callable[[dict], None], backend: str) -> None:
        self.queue: deque[tuple[Job, int]] = deque((tuple(j), 1) for j in jobs)
        self.setup, self.on_row, self.backend = setup, on_row, backend
        self.start_failures = 0
        self.running: dict[tuple, int] = {}  # instance -> workers running one of its jobs

    def take(self, previous: Job | None = None) -> tuple[Job, int] | None:
        """The next (job, attempt) for a worker whose last job was `previous` (None: none left). A worker stays on one
        instance (`instance_of`: the trial's room, task and seed) while it has jobs queued, and a worker moving on takes
        the first instance no worker is on (else the first job queued), so each room's splats, its ground truth and
        shortest path, and a changed world are built by one worker, not by all at once. A job run again goes first."""
        if not self.queue:
            return None
        pick = 0
        if self.queue[0][1] == 1:  # (a lost job, queued again at the front, goes before any preference)
            want = instance_of(previous) if previous is not None else None
            groups = [instance_of(job) for job, _ in self.queue]
            same = [i for i, g in enumerate(groups) if g == want] if want is not None else []
            free = [i for i, g in enumerate(groups) if not self.running.get(g)]
            pick = (same or free or [0])[0]
        item = self.queue[pick]
        del self.queue[pick]
        g = instance_of(item[0])
        self.running[g] = self.running.get(g, 0) + 1
        return item

    def _finished(self, job: Job) -> None:
        g = instance_of(job)
        if self.running.get(g, 0) > 0:
            self.running[g] -= 1

    def result(self, job: Job, attempt: int, msg: tuple) -> None:
        self._finished(job)
        if msg[0] == "row":
            row = dict(msg[1])
            row.update(attempts=attempt, backend=self.backend)
            self.on_row(row)
        else:
            row = failed_row(job, self.setup, f"the episode raised {msg[1]}", attempt, self.backend)
            row["traceback"] = msg[2]
            self.on_row(row)

    def lost(self, job: Job, attempt: int, reason: str) -> None:
        """A worker died running `job`: run it again (first to go), or record it failed after MAX_ATTEMPTS."""
        self._finished(job)
        if attempt < MAX_ATTEMPTS:
            self.queue.appendleft((job, attempt + 1))
        else:
            self.on_row(failed_row(job, self.setup, f"lost {attempt} times: {reason}", attempt, self.backend))

    def died_starting(self, reason: str) -> None:
        """A fresh worker died before its first episode: twice in a row ends the run."""
        self.start_failures += 1
        if self.start_failures >= 2:
            raise WorkerStartError(f"{self.backend} workers die while starting: {reason}")


@dataclass(frozen=True)
class InProcess:
    """The jobs one after another in this process (no worker to lose; the kill hook is not applied)."""

    name: str = "in-process"

    def run_jobs(self, jobs: Sequence[Job], setup: WorkerSetup, on_row: Callable[[dict], None]) -> None:
        from beings_warp.evaluation.evaluate import _worker_init

        threads = setup.cpu_threads or ((os.cpu_count() or 1) if setup.device == "cpu" else None)
        _worker_init(setup.config, setup.device, threads)
        book = _Outcomes(jobs, setup, on_row, self.name)
        while book.queue:
            job, attempt = book.take()
            book.result(job, attempt, _attempt(job, attempt, None))


# ------------------------------------------------------------------ local processes
def _pool_worker(conn, setup: WorkerSetup) -> None:
    """A LocalPool worker: init once, then run each (job, attempt) received until None (or the sweep's end of the pipe closes)."""
    from beings_warp.evaluation.evaluate import _worker_init

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the sweep's to handle: it ends the workers
    try:
        _worker_init(setup.config, setup.device, setup.cpu_threads)
    except Exception as exc:  # noqa: BLE001 - the sweep ends with it (WorkerStartError)
        conn.send(("init_error", _reason(exc)))
        return
    conn.send(("ready",))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        job, attempt = msg
        try:
            conn.send(_attempt(job, attempt, setup.kill_hook))
        except (BrokenPipeError, OSError):
            return


class _Proc:
    """One LocalPool worker process, its end of the pipe and the job it runs."""

    def __init__(self, ctx, setup: WorkerSetup) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_pool_worker, args=(child, setup), daemon=True, name="beings-eval-worker")
        self.proc.start()
        child.close()
        self.ready = False
        self.closing = False
        self.job: tuple[Job, int] | None = None


@dataclass(frozen=True)
class LocalPool:
    """`workers` spawned processes of this machine, one job each at a time; the CPU's cores shared among them."""

    workers: int
    name: str = "pool"

    def run_jobs(self, jobs: Sequence[Job], setup: WorkerSetup, on_row: Callable[[dict], None]) -> None:
        import multiprocessing as mp
        from multiprocessing.connection import wait

        if not jobs:
            return
        n = max(1, min(self.workers, len(jobs)))
        if setup.cpu_threads is None and setup.device == "cpu":
            setup = replace(setup, cpu_threads=max(1, (os.cpu_count() or 1) // n))
        ctx = mp.get_context("spawn")
        book = _Outcomes(jobs, setup, on_row, self.name)
        live: list[_Proc] = []

        def give_job(w: _Proc, previous: Job | None) -> None:
            if book.queue:
                w.job = book.take(previous)
                w.conn.send(w.job)
            else:
                w.job, w.closing = None, True
                w.conn.send(None)

        try:
            live = [_Proc(ctx, setup) for _ in range(n)]
            while live:
                by_handle = {}
                for w in live:
                    by_handle[w.conn] = w
                    by_handle[w.proc.sentinel] = w
                for w in {by_handle[h] for h in wait(list(by_handle))}:
                    alive = self._drain(w, book, give_job)
                    if alive and w.proc.is_alive():
                        continue
                    w.proc.join(5)
                    if w.proc.is_alive():  # its pipe closed but the process lingers
                        w.proc.kill()
                        w.proc.join()
                    w.conn.close()
                    live.remove(w)
                    reason = _exit_reason(w.proc.exitcode)
                    if w.job is not None:
                        book.lost(*w.job, reason)
                    elif not w.ready:
                        book.died_starting(reason)
                    if book.queue and sum(not x.closing for x in live) < n:
                        live.append(_Proc(ctx, setup))  # a fresh worker in place of the lost one
        finally:
            for w in live:
                if w.proc.is_alive():
                    w.proc.kill()
                w.proc.join()
                w.conn.close()

    @staticmethod
    def _drain(w: _Proc, book: _Outcomes, give_job) -> bool:
        """Handle every message `w` has sent; False once its pipe is closed (the process gone)."""
        try:
            while w.conn.poll():
                msg = w.conn.recv()
                if msg[0] == "init_error":
                    raise WorkerStartError(f"a pool worker could not start: {msg[1]}")
                previous = None
                if msg[0] == "ready":
                    w.ready, book.start_failures = True, 0
                else:
                    job, attempt = w.job
                    w.job, previous = None, job
                    book.result(job, attempt, msg)
                give_job(w, previous)
        except (EOFError, OSError, BrokenPipeError):
            return False
        return True


# ------------------------------------------------------------------ Ray
class _EpisodeActor:
    """A Ray actor holding one worker's state (the scene, renderer and caches), built once by `start`."""

    def __init__(self, setup: WorkerSetup) -> None:
        self.setup = setup

    def start(self) -> str | None:
        """Init the worker; the reason if that raised, else None."""
        from beings_warp.evaluation.evaluate import _worker_init

        try:
            _worker_init(self.setup.config, self.setup.device, self.setup.cpu_threads)
        except Exception as exc:  # noqa: BLE001 - the sweep ends with it (WorkerStartError)
            return _reason(exc)
        return None

    def run(self, job: Job, attempt: int) -> tuple:
        return _attempt(job, attempt, self.setup.kill_hook)


def _ray_loss(exc: BaseException) -> str:
    """One line for a lost actor: Ray's first line and its worker's exit detail where it gives one."""
    text = str(exc)
    line = _reason(exc)[:160]
    detail = text.partition("Worker exit detail:")[2].partition("Some common causes")[0].strip().replace("\n", " ")
    return f"{line} {detail[:200]}".strip() if detail else line


def check_address(address: str) -> str:
    """A Ray cluster's address: HOST:PORT (the head's GCS), ray://HOST:PORT (Ray Client) or "auto"; ValueError otherwise."""
    text = address.strip()
    host_port = text.removeprefix("ray://")
    host, _, port = host_port.rpartition(":")
    if text != "auto" and not (host and port.isdigit() and 0 < int(port) < 65536):
        raise ValueError(f"--address {address!r}: expected HOST:PORT of a Ray cluster's head (e.g. 10.0.0.5:6379), ray://HOST:PORT or auto")
    return text


@dataclass(frozen=True)
class RayBackend:
    """Episodes as calls on `workers` Ray actors (0: one per CPU of the cluster on a CPU device, one per GPU on CUDA), each
    reserving its share of CPUs (or one GPU, or a fraction where workers outnumber GPUs). Ray is started here with this
    machine's CPUs unless it already runs in this process or `address` names a cluster (whose nodes need beings-warp
    installed). A worker that has not started after `start_timeout` seconds (the cluster cannot place it) ends the run."""

    workers: int = 0
    address: str | None = None
    start_timeout: float = 300.0
    name: str = "ray"

    def run_jobs(self, jobs: Sequence[Job], setup: WorkerSetup, on_row: Callable[[dict], None]) -> None:
        try:
            import ray
        except ImportError:
            raise ValueError("--backend ray needs Ray: pip install 'beings-warp[ray]'") from None
        if not jobs:
            return
        started = self._connect(ray)
        try:
            self._run(ray, jobs, setup, on_row)
        finally:
            if started:
                ray.shutdown()

    def _connect(self, ray) -> bool:
        """Join or start Ray; True where this call started it (and so shuts it down)."""
        import logging
        import warnings

        if ray.is_initialized():
            return False
        opts = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # Ray's note on CUDA_VISIBLE_DEVICES for CPU-only actors
            if self.address is None:
                ray.init(num_cpus=os.cpu_count() or 1, **opts)
            else:
                address = check_address(self.address)
                try:
                    ray.init(address=address, **opts)
                except Exception as exc:  # noqa: BLE001 - Ray raises ConnectionError, RuntimeError, ...
                    raise WorkerStartError(f"--address {address}: could not join a Ray cluster there ({_reason(exc)})") from None
        return True

    def plan(self, ray, device: str) -> tuple[int, dict, int | None]:
        """(actors, their resource options, CPU threads each) for the cluster Ray reports now."""
        total = ray.cluster_resources()
        node_cpus = max([int(n["Resources"].get("CPU", 0)) for n in ray.nodes() if n.get("Alive")] or [0])
        if device == "cpu":
            cpus = int(total.get("CPU", 0))
            if node_cpus < 1:
                raise WorkerStartError(f"the Ray cluster has no CPUs to run episodes on (resources {total})")
            n = self.workers if self.workers > 0 else cpus
            threads = max(1, min(node_cpus, cpus // n))
            return n, {"num_cpus": threads}, threads
        gpus = float(total.get("GPU", 0))
        if gpus < 1:
            raise WorkerStartError(f"device {device}: the Ray cluster has no GPU (resources {total}); use --device cpu")
        n = self.workers if self.workers > 0 else int(gpus)
        return n, {"num_cpus": 1, "num_gpus": min(1.0, gpus / n)}, None

    def _run(self, ray, jobs: Sequence[Job], setup: WorkerSetup, on_row: Callable[[dict], None]) -> None:
        from ray.exceptions import GetTimeoutError, RayActorError, RayError

        n, resources, threads = self.plan(ray, setup.device)
        n = min(n, len(jobs))
        # an actor sees only the GPU Ray gives it, as cuda:0
        setup = replace(setup, cpu_threads=threads, device="cuda:0" if setup.device.startswith("cuda") else setup.device)
        env = {k: v for k, v in os.environ.items() if k.startswith("BEINGS_") and k != KILL_HOOK_ENV}  # scenes path, cache folder
        options = dict(max_restarts=0, max_task_retries=0, **resources) | ({"runtime_env": {"env_vars": env}} if env else {})
        actor_cls = ray.remote(_EpisodeActor).options(**options)
        book = _Outcomes(jobs, setup, on_row, self.name)
        actors: list = [None] * n
        pending: dict = {}  # ObjectRef -> (slot, job and attempt or None for the start call, when submitted)

        def start(slot: int) -> None:
            actors[slot] = actor_cls.remote(setup)
            pending[actors[slot].start.remote()] = (slot, None, time.monotonic())

        def replace_actor(slot: int, what, reason: str) -> None:
            """The actor of `slot` lost: its job tried again or recorded failed (`book`), a fresh actor in its place."""
            ray.kill(actors[slot])
            actors[slot] = None
            if what is None:
                book.died_starting(reason)
            else:
                book.lost(*what, reason)
            if book.queue:
                start(slot)

        def give_job(slot: int, previous: Job | None) -> None:
            if book.queue:
                job, attempt = book.take(previous)
                pending[actors[slot].run.remote(job, attempt)] = (slot, (job, attempt), time.monotonic())
            else:
                ray.kill(actors[slot])
                actors[slot] = None

        try:
            for slot in range(n):
                start(slot)
            while book.queue or any(what is not None for _, what, _ in pending.values()):  # (actors not placed yet: not waited for at the end)
                if not pending:  # (every actor ended with jobs left: one more)
                    start(actors.index(None))
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=5.0)
                if not ready:
                    stuck = [t for _, what, t in pending.values() if what is None and time.monotonic() - t > self.start_timeout]
                    if stuck and len(stuck) == len(pending):
                        raise WorkerStartError(f"no Ray worker started within {self.start_timeout:.0f} s: the cluster cannot place an actor "
                                               f"needing {resources} (resources {ray.cluster_resources()})")
                    continue
                slot, what, _t = pending.pop(ready[0])
                try:
                    msg = ray.get(ready[0], timeout=60)
                except RayActorError as exc:
                    replace_actor(slot, what, f"its Ray worker was lost ({_ray_loss(exc)})")
                    continue
                except GetTimeoutError:  # (a finished ref whose value cannot be fetched)
                    raise WorkerStartError("a Ray result was ready but could not be fetched within 60 s") from None
                except RayError as exc:  # any other Ray failure of the call: the job tried again or recorded failed, the actor replaced
                    replace_actor(slot, what, f"its Ray call failed ({_reason(exc)[:200]})")
                    continue
                if what is None:
                    if msg is not None:
                        raise WorkerStartError(f"a Ray worker could not start: {msg}")
                    book.start_failures = 0
                else:
                    book.result(*what, msg)
                give_job(slot, None if what is None else what[0])
        finally:
            for a in actors:
                if a is not None:
                    ray.kill(a)


def make_backend(name: str, workers: int, device: str, address: str | None = None) -> Backend:
    """The backend called `name` ("pool" or "ray") with `workers` workers (0: the backend's default: for the pool one per
    core on a CPU device, one on a GPU; one worker on the pool runs in this process); `address` only with "ray"."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {name!r}")
    if workers < 0:
        raise ValueError(f"workers must be >= 0 (0: the backend's default), got {workers}")
    if address is not None and name != "ray":
        raise ValueError(f"--address {address} names a Ray cluster: give --backend ray with it")
    if name == "ray":
        if address is not None:
            check_address(address)
        return RayBackend(workers=workers, address=address)
    workers = workers or ((os.cpu_count() or 1) if device == "cpu" else 1)
    return InProcess() if workers == 1 else LocalPool(workers=workers)
