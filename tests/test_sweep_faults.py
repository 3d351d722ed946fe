"""The sweep's faults (issue 41, item 2) and the CLI's errors: a bad scene refused before any folder or worker, a
failed start that leaves nothing refusing the corrected command, atomic sweep.json and tables, one eval a folder
(a lock naming its holder; a dead holder's lock taken over), every row's settings compared on a resume (sweep.json
lost or not), malformed episode lines reported by line and skipped, failed rows kept out of the tables, and every
error of a command one line and exit 2 (--debug: the traceback), Ctrl-C 130.

The expected settings, messages and table counts are written here from the issue's definitions, not read from the
code under test."""

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

import beings_warp.evaluation.evaluate as ev
from beings_warp.evaluation.evaluate import (
    EPISODES_FILE,
    SETTINGS_KEY,
    EpisodeLineWarning,
    Sweep,
    SweepConfig,
    check_resumable,
    check_sweep,
    episode_lines,
    read_episodes,
    summaries,
    sweep_lock,
    sweep_settings,
    table_markdown,
    write_reports,
    write_sweep_meta,
)
from beings_warp.scene.manifest import ManifestError

# every setting that changes an episode (the issue's list: episode_settings' N, K, rollout views, descriptor, and these)
SETTING_NAMES = {"samples", "horizon", "prediction_voxel", "prediction_lod", "extractor", "max_steps", "step_budget", "goal_camera", "spacing", "camera_gap",
                 "actuation_noise", "map_changes", "split", "exact_math", "scene", "overrides"}


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def _cfg(**kw) -> SweepConfig:
    base = {"tasks": ["easy"], "methods": ["3DGS+BEINGS", "Random"], "trials": 3, "device": "cpu", "samples": 8, "horizon": 2, "max_steps": 6,
            "step_budget": 0.0, "spacing": 0.3}
    return SweepConfig(**{**base, **kw})


def _row(cfg: SweepConfig, method: str, seed: int, rng, on_cpu: bool = True, stamped: bool = True, **kw) -> dict:
    """A finished episode's row as the sweep writes it (the outcome drawn at random)."""
    steps = int(rng.integers(1, cfg.max_steps + 1))
    success = bool(rng.random() < 0.5)
    row = {"scene": "test-field", "task": cfg.tasks[0], "seed": seed, "method": method, "success": success, "steps": steps,
           "spc": float(rng.uniform(0.2, 1.0)) if success else 0.0, "navigation_error": float(rng.uniform(0, 3)),
           "collisions": int(rng.integers(0, 3)), "distance": float(rng.uniform(0, 5)), "poses": [], "stages": [], **kw}
    settings = sweep_settings(cfg, on_cpu)
    row.update({k: settings[k] for k in ("samples", "horizon", "prediction_voxel", "prediction_lod", "extractor", "split")})
    if stamped:
        row[SETTINGS_KEY] = settings
    return row


def _write_rows(out: Path, rows: list, tail: str = "") -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / EPISODES_FILE
    path.write_text("".join(json.dumps(r) + "\n" for r in rows) + tail)
    return path


def _cli(argv, capsys):
    pytest.importorskip("tyro")
    from beings_warp.cli import main

    rc = main(argv)
    captured = capsys.readouterr()
    return rc, captured.err.strip().splitlines(), captured.out


# ---------------------------------------------------------------- the scene and the config, before any folder or worker
@pytest.mark.parametrize("scene,words", [
    ("nosuch.toml", "nosuch.toml: no such scene manifest"),
    ("test-fieldd", "unknown scene 'test-fieldd' (known:"),
    ("BAD", "not valid TOML"),
    ("NONAME", "name"),
])  # fmt: skip
def test_a_bad_scene_is_one_line_before_any_folder(tmp_path, capsys, scene, words):
    if scene == "BAD":
        scene = tmp_path / "bad.toml"
        scene.write_text("name = 'x'\n[room\nmin = 1")
    elif scene == "NONAME":
        scene = tmp_path / "noname.toml"
        scene.write_text("description = 'no name'\n")
    out = tmp_path / "deep" / "eval"
    rc, err, _ = _cli(["eval", "--scene", str(scene), "--trials", "1", "--workers", "2", "--out", str(out), "--device", "cpu"], capsys)
    assert rc == 2 and len(err) == 1 and words in err[0] and err[0].startswith("beings: error: "), err
    assert not (tmp_path / "deep").exists()
    with pytest.raises(ManifestError, match="no task 'nosuch'"):  # a task the scene does not have: the list of its tasks
        check_sweep(_cfg(tasks=["easy", "nosuch"]))
    with pytest.raises(ValueError, match="extractor: .*missing.pt2: no such file"):
        check_sweep(_cfg(extractor=str(tmp_path / "missing.pt2")))
    with pytest.raises(ValueError, match="a split's instances have the tasks easy, medium, hard, got 'kitchen'"):
        check_sweep(_cfg(split="dev", tasks=["kitchen"]))


def test_a_damaged_room_of_a_split_is_one_line_before_any_folder(tmp_path, capsys, monkeypatch):
    from beings_warp.scene.rooms import default_folder

    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "own" / "cache"))  # a rooms folder of this test's own
    rooms = default_folder()
    rooms.mkdir(parents=True)
    (rooms / "dev-001.toml").write_text("name = 'dev-001'\n[room]\nmin = [0, 0")  # a hand edit gone wrong
    out = tmp_path / "eval"
    rc, err, _ = _cli(["eval", "--split", "dev", "--instances", "3", "--methods", "Random", "--device", "cpu", "--out", str(out)], capsys)
    assert rc == 2 and len(err) == 1 and "dev-001.toml: not valid TOML" in err[0], err
    assert not out.exists() and sorted(p.name for p in rooms.iterdir()) == ["dev-001.toml"]  # nothing generated either


def test_a_typo_scene_with_two_workers_ends_in_one_line_not_a_hang(tmp_path):
    """The reported hang: `beings eval --scene test-fieldd` with 2 workers (the pool restarted the worker that could not
    start, forever). In a fresh process, bounded: exit 2, one line, no folder."""
    out = tmp_path / "eval"
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "beings_warp.cli", "eval", "--scene", "test-fieldd", "--workers", "2", "--trials", "1",
                           "--out", str(out), "--device", "cpu"], check=False, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 2 and time.monotonic() - t0 < 240
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "unknown scene 'test-fieldd'" in lines[0], proc.stderr
    assert not out.exists()


def test_a_failed_start_leaves_nothing_that_refuses_the_corrected_command(tmp_path, capsys, monkeypatch):
    # the old fault: a sweep.json of the bad run (scene 'test-fieldd'), no episodes: the corrected run must pass
    out = tmp_path / "old"
    out.mkdir()
    write_sweep_meta(_cfg(scene="test-fieldd", spacing=0.5, max_steps=99), out)
    check_resumable(_cfg(), out, True)
    assert len(Sweep(_cfg(), out).jobs()) == 6
    # a start that fails once the folder exists (a worker that cannot start): one line, and the folder it made is gone
    def broken(self, *args, **kwargs):
        write_sweep_meta(self.config, self.out)
        raise RuntimeError("worker 1 failed to start")

    monkeypatch.setattr(Sweep, "run", broken)
    fresh = tmp_path / "made" / "eval"
    argv = ["eval", "--methods", "Random", "--tasks", "easy", "--trials", "1", "--spacing", "0.3", "--device", "cpu", "--out", str(fresh)]
    rc, err, _ = _cli(argv, capsys)
    assert rc == 2 and len(err) == 2 and "RuntimeError: worker 1 failed to start" in err[1], err  # (the plan's line, then the error)
    assert not (tmp_path / "made").exists()
    # in a folder that was there: it stays, and its sweep.json refuses nothing
    rc, err, _ = _cli([*argv[:-1], str(out)], capsys)
    assert rc == 2 and out.is_dir() and not (out / ev.LOCK_FILE).exists()
    check_resumable(_cfg(spacing=0.25), out, True)


# ---------------------------------------------------------------- atomic files
def test_sweep_json_and_the_tables_are_written_atomically(tmp_path, monkeypatch):
    rng = np.random.default_rng()
    cfg = _cfg(split="dev")  # (a split's sweep draws no trajectory plots: no scene to build here)
    out = tmp_path / "eval"
    rows = [_row(cfg, m, s, rng) for m in cfg.methods for s in range(3)]
    _write_rows(out, rows)
    write_sweep_meta(cfg, out)
    assert json.loads((out / "sweep.json").read_text()) == json.loads(json.dumps(asdict(cfg)))
    written = write_reports(out)
    assert {"table.md", "table.csv", "bars.png"} <= set(written)
    before = {name: (out / name).read_bytes() for name in ("table.md", "table.csv", "sweep.json")}

    def failing_replace(src, dst):  # the rename that makes a new version visible never happens (a crash, a full disk)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", failing_replace)
    _write_rows(out, rows[:2])  # other content: the tables would change
    with pytest.raises(OSError, match="No space left"):
        write_reports(out)
    with pytest.raises(OSError, match="No space left"):
        write_sweep_meta(replace(cfg, trials=9), out)
    monkeypatch.undo()
    assert {name: (out / name).read_bytes() for name in before} == before  # the old versions, whole
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []  # no private sibling left


# ---------------------------------------------------------------- one eval a folder
_HOLDER = textwrap.dedent("""
    import sys, time
    from beings_warp.evaluation.evaluate import sweep_lock
    with sweep_lock(sys.argv[1]):
        print("held", flush=True)
        time.sleep(600)
""")


def _hold(out: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_eval_on_a_folder_is_refused_and_a_dead_holders_lock_is_taken_over(tmp_path, capsys):
    rng = np.random.default_rng()
    cfg = _cfg(methods=["Random"], trials=1)
    out = tmp_path / "eval"
    _write_rows(out, [_row(cfg, "Random", 0, rng)])
    write_sweep_meta(cfg, out)
    episodes = (out / EPISODES_FILE).read_bytes()
    holder = _hold(out)
    try:
        with pytest.raises(ValueError, match=f"another eval \\(pid {holder.pid} on .+\\) is writing to"), sweep_lock(out):
            pass
        rc, err, _ = _cli(["eval", "--methods", "Random", "--tasks", "easy", "--trials", "2", "--samples", "8", "--horizon", "2",
                           "--max-steps", "6", "--step-budget", "0", "--spacing", "0.3", "--device", "cpu", "--out", str(out)], capsys)
        assert rc == 2 and len(err) == 1 and f"pid {holder.pid}" in err[0] and ev.LOCK_FILE in err[0], err
        assert (out / EPISODES_FILE).read_bytes() == episodes  # nothing ran, nothing written
    finally:
        holder.send_signal(signal.SIGKILL)  # as the out-of-memory killer would: no clean-up
        holder.wait(timeout=30)
    assert (out / ev.LOCK_FILE).read_text().split()[0] == str(holder.pid)  # the dead holder's file is still there
    said = []
    with sweep_lock(out, said.append) as path:
        assert path.read_text().split()[0] == str(os.getpid())
        assert len(said) == 1 and f"taking over the stale lock of pid {holder.pid}" in said[0]
        with pytest.raises(ValueError, match=f"pid {os.getpid()}"), sweep_lock(out):  # held: this process's second eval is refused too
            pass
    assert not path.exists()  # let go on leaving
    with sweep_lock(out, said.append):
        pass
    assert len(said) == 1  # a lock let go cleanly is no stale one


# ---------------------------------------------------------------- every row's settings, compared on a resume
def test_rows_record_every_setting_and_a_resume_compares_them_with_or_without_sweep_json(tmp_path):
    rng = np.random.default_rng()
    cfg = _cfg()
    assert set(sweep_settings(cfg, True)) == SETTING_NAMES
    out = tmp_path / "eval"
    _write_rows(out, [_row(cfg, m, s, rng) for m in cfg.methods for s in range(2)])
    changes = {"spacing": 0.3 + float(rng.uniform(0.01, 0.2)), "max_steps": int(rng.integers(7, 99)), "camera_gap": False,
               "step_budget": float(rng.uniform(2.5, 4.0)), "goal_camera": [160, 120, float(rng.uniform(40, 80))],
               "actuation_noise": False, "map_changes": float(rng.uniform(0.1, 1.0)), "split": "dev", "exact_math": True,
               "scene": "demo-room", "samples": int(rng.integers(9, 64)), "horizon": int(rng.integers(3, 9)), "prediction_lod": 1.0,
               "prediction_voxel": 0.1, "extractor": "descriptor.pt2", "overrides": {"mpc.goal_weight": "600"}}  # fmt: skip
    assert set(changes) == SETTING_NAMES
    for meta in ("intact", "deleted", "truncated"):
        if meta == "intact":
            write_sweep_meta(cfg, out)
        elif meta == "deleted":
            (out / "sweep.json").unlink()
        else:
            write_sweep_meta(cfg, out)
            text = (out / "sweep.json").read_text()
            (out / "sweep.json").write_text(text[: len(text) // 3])
        check_resumable(cfg, out, True)  # the same settings: resumes
        check_resumable(replace(cfg, trials=9, methods=["Random"]), out, True)  # more trials, fewer rows: not settings
        for key, value in changes.items():
            with pytest.raises(ValueError, match=f"{EPISODES_FILE} line 1: .* ran with {key}=.*, this run would use {key}={re.escape(repr(value))}"):
                check_resumable(replace(cfg, **{key: value}), out, True)


def test_a_row_from_before_settings_were_recorded_is_refused_once_sweep_json_is_lost(tmp_path):
    rng = np.random.default_rng()
    cfg = _cfg()
    out = tmp_path / "eval"
    _write_rows(out, [_row(cfg, "Random", 0, rng, stamped=False)])
    write_sweep_meta(cfg, out)
    check_resumable(cfg, out, True)  # an old row, sweep.json says the rest: resumes
    with pytest.raises(ValueError, match="ran with max_steps=6, this run would use max_steps=7"):
        check_resumable(replace(cfg, max_steps=7), out, True)
    (out / "sweep.json").unlink()
    for other in (cfg, replace(cfg, spacing=0.25), replace(cfg, max_steps=12)):
        with pytest.raises(ValueError, match="line 1: Random easy seed 0 does not record .* use another --out"):
            check_resumable(other, out, True)
    # a failed row (a worker lost) is no episode: it refuses nothing, and its episode runs again
    _write_rows(out, [{"method": "Random", "task": "easy", "seed": 1, "scene": "test-field", "failed": True, "error": "worker lost (SIGKILL)"}])
    check_resumable(replace(cfg, spacing=0.25), out, True)
    assert (("Random", "easy", 1) in Sweep(replace(cfg, methods=["Random"]), out).jobs())


def test_a_row_appended_without_its_settings_gets_them_from_the_running_sweep(tmp_path):
    rng = np.random.default_rng()
    cfg = _cfg(max_steps=int(rng.integers(2, 40)), spacing=float(rng.uniform(0.1, 0.5)), camera_gap=bool(rng.random() < 0.5))
    out = tmp_path / "eval"
    out.mkdir()
    write_sweep_meta(cfg, out)  # (Sweep.run writes it before its first episode)
    bare = _row(cfg, "Random", 0, rng, stamped=False)
    ev._append(out, bare)
    ev._append(out, {"method": "Random", "task": "easy", "seed": 1, "failed": True, "error": "lost"})
    (row, lost) = read_episodes(out)
    assert row[SETTINGS_KEY] == json.loads(json.dumps(sweep_settings(cfg, True))) and SETTINGS_KEY not in bare
    assert SETTINGS_KEY not in lost  # a failed row is no episode: nothing to compare
    (out / "sweep.json").unlink()
    check_resumable(cfg, out, True)  # the row alone says every setting
    with pytest.raises(ValueError, match="ran with max_steps="):
        check_resumable(replace(cfg, max_steps=cfg.max_steps + 1), out, True)


def test_a_resume_after_sweep_json_is_deleted_is_refused_end_to_end(tmp_path, capsys):
    """A real one-episode sweep; then sweep.json deleted (or cut short): the resume with another --spacing or
    --max-steps is refused in one line naming the setting, and nothing is added to episodes.jsonl."""
    out = tmp_path / "eval"
    argv = ["eval", "--methods", "Random", "--tasks", "easy", "--trials", "1", "--samples", "4", "--horizon", "2", "--max-steps", "2", "--step-budget", "0",
            "--spacing", "0.3", "--workers", "1", "--device", "cpu", "--out", str(out)]
    rc, err, stdout = _cli(argv, capsys)
    assert rc == 0 and "| Random |" in stdout, err
    episodes = (out / EPISODES_FILE).read_bytes()
    (row,) = read_episodes(out)
    want = _cfg(methods=["Random"], trials=1, samples=4, horizon=2, max_steps=2)
    assert row[SETTINGS_KEY] == json.loads(json.dumps(sweep_settings(want, True)))  # every setting, in the row itself
    for damage in ("delete", "truncate"):
        if damage == "delete":
            (out / "sweep.json").unlink()
        else:
            (out / "sweep.json").write_text('{"scene": "test-fi')
        for flag, value, key in (("--spacing", "0.35", "spacing"), ("--max-steps", "3", "max_steps")):
            changed = list(argv)
            changed[changed.index(flag) + 1] = value
            rc, err, _ = _cli([*changed, "--trials", "2"], capsys)
            assert rc == 2 and len(err) == 1 and f"line 1: Random easy seed 0 ran with {key}=" in err[0] and f"{key}={value}" in err[0], err
            assert (out / EPISODES_FILE).read_bytes() == episodes


# ---------------------------------------------------------------- malformed lines
def test_malformed_lines_are_reported_by_line_once_each_and_skipped(tmp_path):
    rng = np.random.default_rng()
    cfg = _cfg()
    out = tmp_path / "eval"
    good = [_row(cfg, "Random", s, rng) for s in range(3)]
    bad = ["{}", "123", "null", '{"method": "Random", "task": "easy"}', '"text"', "[1, 2]", json.dumps(good[1])[:40],
           json.dumps({**good[0], "seed": -1}), json.dumps({**good[0], "seed": 1.5}), json.dumps({**good[0], "spc": "high"}), "garbage"]
    lines = [json.dumps(good[0]), *bad, json.dumps(good[1]), json.dumps(good[0]), json.dumps(good[2])]
    (out).mkdir()
    (out / EPISODES_FILE).write_text("\n".join(lines) + "\n" + json.dumps(good[2])[:25])  # and a cut-off last line
    said = []
    got = episode_lines(out, said.append)
    want_bad = [2 + i for i in range(len(bad))]
    duplicate = 2 + len(bad) + 1  # good[0] again
    cut = len(lines) + 1
    assert [n for n, _ in got] == [1, len(bad) + 2, len(lines)] and [r for _, r in got] == [good[0], good[1], good[2]]
    assert len(said) == len(bad) + 2, said
    for n, message in zip([*want_bad, duplicate, cut], said):
        assert message.startswith(f"{out / EPISODES_FILE} line {n}: ") and message.endswith("skipped"), message
    assert "cut off" in said[-1] and "the first on line 1" in said[-2] and "without seed, success" in said[3]
    assert "cut off (an interrupted write); skipped" in said[6] and "not JSON (Expecting value at column 1)" in said[10]
    assert "got 123" in said[1] and "got null" in said[2] and "seed must be an integer >= 0, got -1" in said[7] and "spc must be numbers" in said[9]
    with warnings.catch_warnings(record=True) as caught:  # the default: one EpisodeLineWarning a line
        warnings.simplefilter("always")
        assert read_episodes(out) == good
    assert [str(w.message) for w in caught if w.category is EpisodeLineWarning] == said
    table_markdown(read_episodes(out, on_bad=lambda m: None))  # what is left makes a table, no traceback


def test_malformed_lines_in_a_folder_are_one_warning_each_in_the_cli(tmp_path, capsys, monkeypatch):
    rng = np.random.default_rng()
    cfg = _cfg(split="dev", methods=["Random"], trials=2)
    out = tmp_path / "eval"
    rows = [_row(cfg, "Random", s, rng, scene=f"dev-{s:03d}") for s in range(2)]
    _write_rows(out, rows[:1], tail="{}\n123\nnull\n" + json.dumps(rows[1]) + "\n" + '{"method": "Ran')
    write_sweep_meta(cfg, out)
    # nothing to run but the cut-off one: dry the run with a fake Sweep.run that records the jobs
    ran = []
    pytest.importorskip("tyro")
    from beings_warp import cli

    monkeypatch.setattr(Sweep, "run", lambda self, workers=1, on_result=None, **kw: ran.append(self.jobs()) or 0)
    rc = cli.main(["eval", "--split", "dev", "--instances", "2", "--methods", "Random", "--tasks", "easy", "--samples", "8", "--horizon",
                   "2", "--max-steps", "6", "--step-budget", "0", "--spacing", "0.3", "--device", "cpu", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0 and "Traceback" not in err, err
    warned = [line for line in err.splitlines() if line.startswith("warning:")]
    assert [int(w.split(" line ")[1].split(":")[0]) for w in warned] == [2, 3, 4, 6], warned
    assert ran == [[]]  # both episodes are in the file


# ---------------------------------------------------------------- failed rows are no episodes
def test_failed_rows_are_not_counted_in_the_tables(tmp_path):
    rng = np.random.default_rng()
    cfg = _cfg(split="dev", trials=6)
    rows = [_row(cfg, m, s, rng) for m in cfg.methods for s in range(6)]
    failed = [{"method": "Random", "task": "easy", "seed": 6 + k, "scene": "dev-006", "failed": True, "error": f"worker lost twice ({k})"}
              for k in range(2)]
    mixed = rows[:3] + failed[:1] + rows[3:] + failed[1:]
    for (m, t), s in summaries(mixed).items():
        mine = [r for r in rows if r["method"] == m]
        assert s.trials == len(mine) == 6
        assert s.sr == pytest.approx(100.0 * sum(r["success"] for r in mine) / len(mine))
        assert s.spc_all == pytest.approx(sum(r["spc"] for r in mine) / len(mine))
    md = table_markdown(mixed)
    assert md.startswith(table_markdown(rows).rstrip("\n"))
    assert "2 episode(s) failed to run" in md and "Random easy seed 7: worker lost twice (1)" in md
    out = tmp_path / "eval"
    _write_rows(out, mixed)
    write_reports(out)
    csv_rows = (out / "table.csv").read_text().splitlines()[1:]
    assert len(csv_rows) == 2 and all(line.split(",")[2] == "6" for line in csv_rows)
    _write_rows(out, failed)
    with pytest.raises(ValueError, match="no finished episodes to report"):
        write_reports(out)


# ---------------------------------------------------------------- the CLI: every error one line, exit 2
@pytest.mark.parametrize("exc,words", [
    (KeyError("samples"), "KeyError: 'samples' (an internal error: --debug for the traceback)"),
    (RuntimeError("Warp CUDA error 2:\nout of memory"), "RuntimeError: Warp CUDA error 2: out of memory"),
    (MemoryError(), "out of memory (MemoryError)"),
    (ZeroDivisionError("division by zero"), "ZeroDivisionError: division by zero"),
    (AssertionError(), "AssertionError (an internal error"),
    (ValueError("scene.toml: camera.width: must be positive, got 0"), "scene.toml: camera.width: must be positive, got 0"),
    (FileNotFoundError(2, "No such file or directory", "x.ply"), "No such file or directory: 'x.ply'"),
])  # fmt: skip
def test_every_error_of_a_command_is_one_line_and_exit_2(capsys, monkeypatch, exc, words):
    pytest.importorskip("tyro")
    from beings_warp import cli

    def fail(self, say):
        raise exc

    monkeypatch.setattr(cli.DevicesCommand, "main", fail)
    rc, err, _ = _cli(["devices"], capsys)
    assert rc == 2 and len(err) == 1 and err[0].startswith("beings: error: ") and words in err[0], err
    for argv in (["--debug", "devices"], ["devices", "--debug"]):  # a global flag, before or after the command
        rc, err, _ = _cli(argv, capsys)
        assert rc == 2 and err[0] == "Traceback (most recent call last):" and "in fail" in "\n".join(err), err
        assert err[-1].startswith("beings: error: ") and words in err[-1]


def test_ctrl_c_is_one_line_and_exit_130(capsys, monkeypatch):
    pytest.importorskip("tyro")
    from beings_warp import cli

    def interrupted(self, say):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.DevicesCommand, "main", interrupted)
    rc, err, _ = _cli(["devices"], capsys)
    assert rc == 130 and err == ["beings: interrupted"]


def test_a_row_from_before_a_setting_existed_reads_as_what_it_ran_with(tmp_path):
    """Rows whose settings predate step_budget and goal_camera ran with max_steps alone and the robot's camera: a resume
    with --step-budget 0 goes on, one with the default budget is refused naming step_budget=0.0."""
    rng = np.random.default_rng()
    cfg = _cfg(step_budget=0.0)
    row = _row(cfg, "Random", 0, rng)
    for key in ("step_budget", "goal_camera"):
        del row["settings"][key]
    out = tmp_path / "eval"
    _write_rows(out, [row])
    check_resumable(cfg, out, True)
    with pytest.raises(ValueError, match="ran with step_budget=0.0, this run would use step_budget=2.0"):
        check_resumable(replace(cfg, step_budget=2.0), out, True)
    with pytest.raises(ValueError, match="ran with goal_camera=None"):
        check_resumable(replace(cfg, goal_camera=(64, 48, 60.0)), out, True)
