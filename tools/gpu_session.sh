#!/usr/bin/env bash
# One sitting on a GPU machine, the most needed figures first, each stage under its own time limit.
#
#     OUT=/tmp/gpu bash tools/gpu_session.sh            # PYTHONPATH must already reach warp-lang
#
# On this project's device machine (warp-lang travels in two parts, .device-warp/a and b, one per call;
# a path not named in a call's carry is removed there, so part a is copied out of the tree first):
#   call 1, carry [".device-warp/a", ".whl"]:
#     cp .device-warp/a/warp.part.00 /tmp/wp.part.00; python3 -m pip install -q --no-index --no-deps
#     --no-compile --target /tmp/site .whl/*.whl; (cd /tmp && TORCH_CUDA_ARCH_LIST=9.0 PYTHONPATH=/tmp/site
#     setsid nohup python3 -c "from gsplat.cuda._backend import _C" > /tmp/gsplat_build.log 2>&1 &)
#   call 2 at once, carry [".device-warp/b"]:
#     cat /tmp/wp.part.00 .device-warp/b/warp.part.01 | python3 -c "import sys,tarfile;
#     tarfile.open(fileobj=sys.stdin.buffer, mode='r|xz').extractall('/tmp/site')" &&
#     export PYTHONPATH=/tmp/site:$PWD && OUT=$OUT timeout 430 bash tools/gpu_session.sh
# (2026-12-15 on an H100: the whole script ran in 4 min; gsplat's compile had finished by its stage.)
#
# STAGES (default: all, in this order) picks stages: tests profile bench headline gsplat mpc floor episodes render.
# Writes $OUT/log.txt (card, versions, every stage's output), $OUT/pytest_cuda.txt and the JSON
# results of the benchmarks (at most 8 files: what the device machine sends back).
set -u
OUT=${OUT:-/tmp/gpu}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 BEINGS_CACHE_DIR=${BEINGS_CACHE_DIR:-/tmp/beings-cache}
log="$OUT/log.txt"
{
    date -u
    nvidia-smi -L
    python3 -c "import warp, torch, numpy; print('warp', warp.__version__, 'torch', torch.__version__, 'numpy', numpy.__version__)"
} 2>&1 | tee "$log"

stage() {  # stage NAME SECONDS COMMAND...
    local name=$1 limit=$2
    shift 2
    echo "== $name (limit ${limit}s)" | tee -a "$log"
    local t0=$SECONDS
    timeout "$limit" "$@" 2>&1 | grep -v "^Warp CUDA warning" | tee -a "$log" | tail -n "${TAIL:-30}"
    echo "== $name: exit ${PIPESTATUS[0]}, $((SECONDS - t0)) s" | tee -a "$log"
}

want() { [[ " ${STAGES:-tests profile bench headline gsplat mpc floor episodes render} " == *" $1 "* ]]; }

# GPU Warp builds carry no CPU compiler: the tests run on cuda alone there.
want tests && stage tests "${TESTS_LIMIT:-200}" env BEINGS_TEST_DEVICES=cuda python3 -m pytest -q -p no:cacheprovider ${TEST_FILES:-tests} -o addopts="" --tb=short -rfE \
    --junitxml="$OUT/pytest_cuda.xml"
want profile && TAIL=80 stage profile "${PROFILE_LIMIT:-150}" python3 tools/gpu_profile.py --device cuda ${PROFILE_ARGS:-} --out "$OUT/profile.json"
if want bench; then  # the speed issue's one-run benchmark, with the compositor the profile found fastest at 8x8 tiles
    C=$(python3 -c "import json; d = json.load(open('${PROFILE:-$OUT/profile.json}')); print(min((r for r in d['render'] if r['tile'] == 8), key=lambda r: r['wall_ms'])['compositor'])" 2>/dev/null || echo auto)
    TAIL=60 stage bench "${BENCH_LIMIT:-300}" python3 -m beings_warp.cli bench --device cuda --compositor "$C" --repeats 3 --loop-views 8 ${BENCH_ARGS:-} --out "$OUT/bench.json"
fi
want headline && stage headline 90 bash -c 'for c in pixels shared; do python3 tools/bench_headline.py --device cuda --tile-size 8 --compositor $c --stages; done'
if want gsplat && python3 -c "import gsplat" 2>/dev/null; then
    stage gsplat "${GSPLAT_LIMIT:-240}" python3 tools/bench_gsplat.py --device cuda --tile-size 8 --compositor "${COMPOSITOR:-auto}" \
        --views 512 2048 --resolutions 64x48 160x120 --repeats 5 --loop-views 16 --out "$OUT/gsplat.json"
fi
want mpc && stage mpc 120 python3 tools/bench_mpc.py --device cuda --samples 32 64 128 256 --horizon 5 8 10 --out "$OUT/mpc_cuda.json"
want floor && stage floor 60 python3 tools/bench_floor.py --device cuda --out "$OUT/floor.json"
want episodes && stage episodes 150 bash -c 'for t in easy medium hard; do python3 -m beings_warp.cli run --task $t --device cuda | tail -n 1; done'
want render && stage render 150 python3 tools/bench_render.py --device cuda --out "$OUT/render_cuda.json"
