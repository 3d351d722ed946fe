"""README's robot loop runs as written: the block after its `<!-- robot-loop -->` marker, executed on the CPU."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def robot_loop_block() -> str:
    match = re.search(r"<!-- robot-loop -->\n```python\n(.*?)\n```", README.read_text(), re.S)
    assert match, "README.md lost its <!-- robot-loop --> block"
    return match.group(1)


def test_readme_robot_loop_reaches_the_easy_goal(monkeypatch, capsys, tmp_path):
    import beings_warp.evaluation.catalog as scenes

    load = scenes.load
    # A coarser field (fewer splats) keeps the test short; the code is the README's, line for line.
    monkeypatch.setattr(scenes, "load", lambda name, **kw: load(name, **({"spacing": 0.2} | kw)))
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))
    code = robot_loop_block()
    assert "Navigator(" in code and "nav.step(" in code and "robot.apply(" in code
    namespace: dict = {}
    exec(compile(code, str(README) + ":robot-loop", "exec"), namespace)
    printed = capsys.readouterr().out
    assert namespace["nav"].reached, printed
    assert printed.startswith("reached after ") and namespace["step"] < 50
    assert namespace["robot"].collisions == 0
