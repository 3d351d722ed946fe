#!/usr/bin/env bash
# The GPU checks and measurements of a CUDA host in one command, most needed first, each stage under its own time
# limit, so a run cut short still leaves what it wrote under $OUT (default /tmp/gpu):
#   1. the test suite on cuda alone (TEST_FILES narrows it, TESTS_K is a pytest -k expression);
#   2. tools/gpu_profile.py: the headline render (512 views of the test field at 64x48, 8x8 tiles) and the MPC step
#      N = 64, K = 8 with the 2 px level of detail, eager and as a CUDA graph, kernel by kernel;
#   3. beings bench: the render against gsplat's batched call and one call per view, the floor, the MPC grid,
#      one episode per task (BENCH_ARGS narrows it, e.g. "--views 64 512 --resolutions 64x48 --scenes field");
#   4. a short GPU eval of 3DGS+BEINGS with the defaults (EVAL_TRIALS seeds per task, default 3).
# AB_TREE=<older tree> first times tools/gpu_ab.sh's before/after (that tree, then this one; ab.txt).
# SKIP_<STAGE>=1 leaves a stage out (TESTS, PROFILE, BENCH, EVAL); limits in seconds: TESTS_LIMIT 170,
# PROFILE_LIMIT 60, BENCH_LIMIT 250, EVAL_LIMIT 100, AB_LIMIT 75 a tree.
#
# Where warp-lang, plyfile and tyro are importable (pip, or PYTHONPATH), run it from the repository's root:
#     bash tools/gpu_checks.sh
# The package itself need not be installed: it is laid out under /tmp/pkg (tools/stage_package.sh) and imported
# from there. On a host without network access, bring warp-lang as ../shared/device/prepare-warp.sh packs it
# (unpacked into /tmp/site), the pure-Python wheels of tools/device_wheels.sh (.whl/, installed with
# `python3 -m pip install -q --no-index --no-deps --target /tmp/site .whl/*.whl`), and, to skip the kernels'
# first compile (about 25 s for the binning module, 2-6 s a compositor build), the kernel cache that
# tools/device_kernel_cache.py builds without a GPU (copied to $WARP_CACHE_PATH); then export PYTHONPATH=/tmp/site.
set -u
here=$(cd "$(dirname "$0")/.." && pwd)
export PYTHONUNBUFFERED=1 OUT=${OUT:-/tmp/gpu} BEINGS_CACHE_DIR=${BEINGS_CACHE_DIR:-/tmp/beings-cache}
export WARP_CACHE_PATH=${WARP_CACHE_PATH:-/tmp/warp-cache}
bash "$here/tools/stage_package.sh" /tmp/pkg "$here"
export PYTHONPATH=/tmp/pkg${PYTHONPATH:+:$PYTHONPATH}
mkdir -p "$OUT"
{ date -u; nvidia-smi -L | sed 's/ (UUID.*//'; python3 -c "import warp, torch; print('warp', warp.__version__, 'torch', torch.__version__)"; } 2>&1 | tee "$OUT/card.txt"

stage() {  # stage NAME SECONDS LOG COMMAND...
    local name=$1 limit=$2 log=$3
    shift 3
    echo "== $name (limit ${limit}s)" | tee -a "$OUT/card.txt"
    local t0=$SECONDS
    timeout -s INT -k 15 "$limit" "$@" 2>&1 | grep -v "CUDA warning" > "$log"  # (SIGINT: pytest reports its failures so far)
    echo "== $name: exit ${PIPESTATUS[0]}, $((SECONDS - t0)) s" | tee -a "$OUT/card.txt"
    tail -n "${TAIL:-20}" "$log"
}

if [ -n "${AB_TREE:-}" ]; then
    echo "== ab $AB_TREE" | tee -a "$OUT/card.txt"
    OUT=/tmp/ab SKIP_TESTS=1 REPEATS=5 PROFILE_LIMIT="${AB_LIMIT:-75}" bash "$here/tools/gpu_ab.sh" "$AB_TREE" > "$OUT/ab.txt" 2>&1
    head -n 24 "$OUT/ab.txt"
fi
# (GPU builds of warp-lang may carry no CPU compiler: the tests run on cuda alone.)
[ -z "${SKIP_TESTS:-}" ] && TAIL=6 stage tests "${TESTS_LIMIT:-170}" "$OUT/tests.txt" env BEINGS_TEST_DEVICES=cuda python3 -P -m pytest -q -p no:cacheprovider \
    ${TEST_FILES:-tests} ${TESTS_K:+-k "$TESTS_K"} -o addopts="" --tb=short -rfE
[ -z "${SKIP_PROFILE:-}" ] && TAIL=14 stage profile "${PROFILE_LIMIT:-60}" "$OUT/profile.txt" python3 tools/gpu_profile.py --device cuda --tile-sizes 8 --repeats 5 \
    --out "$OUT/profile.json"
[ -z "${SKIP_BENCH:-}" ] && TAIL=70 stage bench "${BENCH_LIMIT:-250}" "$OUT/bench.txt" python3 -P -m beings_warp.cli bench --device cuda \
    --repeats 3 --loop-views 8 ${BENCH_ARGS:-} --out "$OUT/bench.json"
if [ -z "${SKIP_EVAL:-}" ]; then
    TAIL=6 stage eval "${EVAL_LIMIT:-100}" /tmp/eval.txt python3 -P -m beings_warp.cli eval --device cuda \
        --methods 3DGS+BEINGS --trials "${EVAL_TRIALS:-3}" --out /tmp/eval-cuda
    cp /tmp/eval-cuda/table.md "$OUT/eval_table.md" 2>/dev/null
fi
true
