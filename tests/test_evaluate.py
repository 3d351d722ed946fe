"""The benchmark sweep end to end on a tiny matrix: files, table, and resuming after an interruption."""

import json

import pytest

import beings_warp.baselines.methods as methods
from beings_warp.evaluation.evaluate import (
    EPISODES_FILE,
    Sweep,
    SweepConfig,
    read_episodes,
    table_markdown,
    write_reports,
)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def test_tiny_sweep_writes_table_plots_and_resumes(tmp_path, one_device):
    cfg = SweepConfig(
        tasks=["easy"], methods=["3DGS+BEINGS", "Semantic+Directly"], trials=2, device=one_device, samples=8, horizon=2, max_steps=6, spacing=0.2,
        step_budget=0.5,  # the easy path's 6 least steps: a limit of max(6, 3) = 6
    )
    out = tmp_path / "eval"
    sweep = Sweep(cfg, out)
    assert len(sweep.jobs()) == 4
    seen = []
    assert sweep.run(workers=1, on_result=lambda row, total: seen.append(row)) == 4
    rows = read_episodes(out)
    assert len(rows) == 4 and {(r["method"], r["seed"]) for r in rows} == {(m, s) for m in cfg.methods for s in (0, 1)}
    for r in rows:
        assert r["task"] == "easy" and 0 <= r["steps"] <= 6 and 0.0 <= r["spc"] <= 1.0 and len(r["poses"]) == len(r["stages"])
        assert r["step_limit"] == 6 and r["settings"]["step_budget"] == 0.5
        assert r["path_cost"] == pytest.approx(50 * r["distance"] + 1000 * r["collisions"])

    # an interruption: the last line cut in half, one episode lost; a rerun repeats only that one
    path = out / EPISODES_FILE
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:3]) + "\n" + lines[3][: len(lines[3]) // 2])
    assert len(read_episodes(out)) == 3
    lost = json.loads(lines[3])
    assert Sweep(cfg, out).jobs() == [(lost["method"], "easy", lost["seed"])]
    assert Sweep(cfg, out).run(workers=1) == 1
    rows = read_episodes(out)
    assert len(rows) == 4 and Sweep(cfg, out).jobs() == [] and Sweep(cfg, out).run() == 0
    again = next(r for r in rows if (r["method"], r["seed"]) == (lost["method"], lost["seed"]))
    if one_device == "cpu":
        assert again["poses"] == lost["poses"]  # same seed, same episode

    # more trials extend the folder; other settings would mix two experiments in one table: refused
    from dataclasses import replace

    from beings_warp.evaluation.evaluate import check_resumable

    on_cpu = one_device == "cpu"
    check_resumable(replace(cfg, trials=3, tasks=["easy", "hard"]), out, on_cpu)
    for change, name in (({"prediction_lod": 1.0}, "prediction_lod"), ({"horizon": 3}, "horizon"), ({"spacing": 0.25}, "spacing"), ({"step_budget": 2.0}, "step_budget"),
                         ({"exact_math": True}, "exact_math"), ({"extractor": "descriptor.pt2"}, "extractor")):
        with pytest.raises(ValueError, match=f"{name}=") as err:
            Sweep(replace(cfg, **change), out).run(workers=1)
        assert str(out) in str(err.value)
    assert len(read_episodes(out)) == 4

    written = write_reports(out)
    assert set(written) == {"table.md", "table.csv", "trajectories_easy.png", "bars.png"}
    assert all(p.stat().st_size > 0 for p in written.values())
    md = table_markdown(rows)
    assert "| 3DGS+BEINGS |" in md and "| Semantic+Directly |" in md and "easy SR" in md
    csv_lines = (out / "table.csv").read_text().splitlines()
    assert len(csv_lines) == 3 and csv_lines[0].startswith("method,task,trials,SR")


def test_bad_sweep_options_are_refused():
    with pytest.raises(ValueError, match="unknown method"):
        SweepConfig(methods=["BEINGS++"])
    with pytest.raises(ValueError, match="trials"):
        SweepConfig(trials=0)
    for bad in (-1.0, float("nan"), 1e9):
        with pytest.raises(ValueError, match="step_budget"):
            SweepConfig(step_budget=bad)
    assert len(methods.METHODS) == 20 and methods.METHODS[7] == "3DGS+BEINGS" and "BEINGS fixed prior" in methods.METHODS
    assert methods.METHODS[-1] == "3DGS+Directly+planner"
