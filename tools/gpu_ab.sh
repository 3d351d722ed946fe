#!/usr/bin/env bash
# Before/after on one card in one run: tools/gpu_profile.py (the headline render with the shared compositor at
# 8x8 tiles, and the MPC step N = 64, K = 8 with the 2 px LOD, eager and as a CUDA graph, kernel by kernel) from
# one or more older trees and then from this one, alternated ROUNDS times, then the MPC tests on CUDA. Several
# trees isolate the commits of a series (e.g. one per change) on one card.
#
#   for c in aec3277 1a58a0d; do rm -rf .ab/$c && mkdir -p .ab/$c && git archive $c beings_warp kernels scenes tools \
#       pyproject.toml | tar -x -C .ab/$c; done     (/.ab/ in .git/info/exclude)
#   bash tools/gpu_ab.sh .ab/aec3277 .ab/1a58a0d    (warp-lang and plyfile importable from /tmp/site: tools/gpu_checks.sh's header)
# Each tree is laid out as installed (tools/stage_package.sh) under /tmp/pkg-<name>; each profile compiles its
# tree's kernels first (tens of seconds on a fresh machine). Limits (s): PROFILE_LIMIT 75
# per profile, TESTS_LIMIT 90 (SKIP_TESTS=1: none); ROUNDS (default 1), REPEATS (default 7), TEST_FILES (default tests/test_mpc.py);
# Keeps JSON for this tree only (a device call sends back about 8 files). THIS_COMPOSITORS (default "shared"): this tree's compositors (its step takes the fastest at 8x8).
set -u
here=$(cd "$(dirname "$0")/.." && pwd)
[ $# -ge 1 ] || { echo "usage: tools/gpu_ab.sh OLDER_TREE..." >&2; exit 2; }
export PYTHONUNBUFFERED=1 BEINGS_CACHE_DIR=${BEINGS_CACHE_DIR:-/tmp/beings-cache} OUT=${OUT:-/tmp/gpu-ab}
mkdir -p "$OUT"
PYTHONPATH=/tmp/site python3 -c "import warp, plyfile" 2>/dev/null || { echo "gpu_ab.sh: warp or plyfile missing from /tmp/site (call 1 installs plyfile from .whl)" >&2; exit 2; }
{ date -u; nvidia-smi -L; lscpu | grep "Model name"; } 2>&1 | tee "$OUT/card.txt"
for i in $(seq "${ROUNDS:-1}"); do
    for tree in "$@" .; do
        dir=$(cd "$tree" && pwd)
        side=$(basename "$dir")
        comps=shared
        [ "$tree" = . ] && side=this && comps=${THIS_COMPOSITORS:-shared}
        t0=$SECONDS
        bash "$here/tools/stage_package.sh" "/tmp/pkg-$side" "$dir"
        (cd "$dir" && PYTHONPATH=/tmp/site:/tmp/pkg-$side timeout "${PROFILE_LIMIT:-75}" python3 tools/gpu_profile.py --device cuda --compositors $comps \
            --tile-sizes 8 --prediction-voxels --prediction-lods 2 --repeats "${REPEATS:-7}" $([ "$side" = this ] && echo --out "$OUT/prof_${side}_$i.json") 2>&1 \
            | grep -v "CUDA warning" > "$OUT/prof_${side}_$i.txt")
        echo "== $side $i ($((SECONDS - t0)) s)"
        grep -E "^\| |render \+ describe|failed|Error" "$OUT/prof_${side}_$i.txt" | head -10
    done
done
[ -n "${SKIP_TESTS:-}" ] && exit 0
t0=$SECONDS
PYTHONPATH=/tmp/site:/tmp/pkg-this BEINGS_TEST_DEVICES=cuda timeout "${TESTS_LIMIT:-90}" python3 -P -m pytest -q -p no:cacheprovider ${TEST_FILES:-tests/test_mpc.py} \
    -o addopts="" --tb=short -rfE 2>&1 | grep -v "CUDA warning" > "$OUT/tests.txt"
echo "== tests ($((SECONDS - t0)) s)"
tail -n 12 "$OUT/tests.txt"
