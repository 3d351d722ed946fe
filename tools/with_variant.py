"""Run the `beings` CLI with one of tools/register_sweep.py's variants installed: the renderer's binning kernels,
compositor build and switches swapped as the sweep swaps them, so a whole benchmark runs with what a sweep found
fastest.

    python tools/with_variant.py G,Q,c80 bench --device cuda --out bench.json
    python tools/with_variant.py fastest:/tmp/keep/sweep.json bench --device cuda --out bench.json

VARIANT is a sweep variant (`base`, `S`, `G,Q,c80`, ...: register_sweep's docstring) or `fastest:PATH`, the variant
of PATH (a `register_sweep.py --out` JSON) whose render took the least wall time among those that drew base's
images (`register_sweep.fastest`; base where none did, or where PATH cannot be read). The variant is printed
first; the rest of the arguments are the CLI's.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import register_sweep  # noqa: E402


def chosen_variant(text: str) -> str:
    """The variant VARIANT names (`fastest:PATH` read from the sweep's JSON)."""
    if not text.startswith("fastest:"):
        return text
    path = Path(text.removeprefix("fastest:"))
    try:
        return register_sweep.fastest(json.loads(path.read_text()))
    except (OSError, ValueError) as exc:
        print(f"with_variant: {path}: {exc}; using base", file=sys.stderr)
        return "base"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    variant = chosen_variant(argv[0])
    register_sweep.install(register_sweep.parse_variant(variant))  # (a bad variant: SystemExit naming it)
    print(f"with_variant: {variant}", flush=True)
    from beings_warp.cli import main as cli_main

    try:
        return cli_main(argv[1:]) or 0
    finally:
        register_sweep.install({})


if __name__ == "__main__":
    sys.exit(main())
