#!/usr/bin/env bash
# The speed issue's measurements in ONE device call (at most 600 s), most needed first, each stage under its own
# time limit (a call cut short still returns what it wrote under $OUT):
#   1. the CUDA tests (the whole suite by default: TEST_FILES narrows it);
#   1b. tools/register_sweep.py: register budgets, binning block sizes and the compositor's builds, render and
#       MPC step; tools/sort_keys_ab.py: uint32 against int64 sort keys, the render's stages (into sweep.txt);
#   2. tools/gpu_profile.py: the headline render per compositor, the MPC step N = 64, K = 8 from the splats as
#      given, merged per 0.12 m and with the 1 and 2 px LOD, eager and as a CUDA graph, kernel by kernel;
#   3. beings bench: render sweep against gsplat and one call per view, floor, MPC grid, one episode per task;
#   4. a short GPU eval of 3DGS+BEINGS with the defaults (EVAL_TRIALS seeds per task).
#
# Here first (a new checkout has neither): bash ../shared/device/prepare-warp.sh; bash tools/device_wheels.sh; and the
# card's kernel cache (tools/device_kernel_cache.py's docstring: the card's Warp in .device-warp/host, about 110 s, 4.3 MB).
# Procedure on this project's device machine (warp-lang travels in two parts; a path not named in a call's
# carry is removed there, so call 1 copies part a out of the tree):
#   call 1, carry [".device-warp/a", ".whl", ".device-cache"]:
#     cp .device-warp/a/warp.part.00 /tmp/wp.part.00; mkdir -p /tmp/warp-cache && cp -r .device-cache/* /tmp/warp-cache/; python3 -m pip install -q --no-index --no-deps --no-compile
#     --no-cache-dir --target /tmp/site .whl/*.whl; cd /tmp && (TORCH_CUDA_ARCH_LIST=9.0 MAX_JOBS=14
#     PYTHONPATH=/tmp/site setsid nohup python3 -c "from gsplat.cuda._backend import _C" > /tmp/gsplat_build.log 2>&1 &)
#   call 2 at once (a machine stays warm 30 s after a call), carry [".device-warp/b"]:
#     cat /tmp/wp.part.00 .device-warp/b/warp.part.01 | python3 -c "import sys,tarfile;
#     tarfile.open(fileobj=sys.stdin.buffer, mode='r|xz').extractall('/tmp/site')" &&
#     export PYTHONPATH=/tmp/site:$PWD && bash tools/gpu_sitting.sh
# While the machine stays warm, later calls start with `export PYTHONPATH=/tmp/site:$PWD WARP_CACHE_PATH=/tmp/warp-cache;` (this
# script sets the cache itself) (2026-12-15: a warm
# machine took four more calls this way, each within 30 s of the last).
# The twenty-ninth session (2026-12-21) ran four H100 machines this way: with the prebuilt cache the whole CUDA suite
# takes about 90 s of one call (TESTS_LIMIT=170, no TEST_FILES), so a sitting of two calls holds the suite, a sweep
# and a narrowed bench. The thirtieth session (2026-12-21 night) ran its sittings so on an H100 and three H200s (each
# machine with the whole working tree, .device-warp/a, .whl and .device-cache under the 64 MiB a call carries: prune
# .device-cache by rebuilding it, 6.6 MB, when it grows past about 8 MB). The next sitting (planned):
#   call 2: the extraction above, then TESTS_LIMIT=170 SWEEP_LIMIT=120 SKIP_SORT_KEYS=1 SKIP_PROFILE=1 SKIP_EVAL=1
#     BENCH_LIMIT=250 BENCH_ARGS="--resolutions 64x48 96x72 160x120 --scenes field --samples 64 256 --horizons 8 --render-lods"
#     bash tools/gpu_sitting.sh   (the suite, last run whole at d3aaf17; the sweep's default list; the segments'
#     bench on an H100, which ran them only on H200s)
#   call 3: python3 -m beings_warp.cli bench --device cuda --repeats 3 --loop-views 8 --scenes room1m --render-lods
#     --tasks easy medium hard --out $OUT/bench_room.json  (the room with the segments; the MPC grid)
# Budget: a failed start costs 90 s (H100 pool) to 180 s (either card; 2026-12-21 one nvidia-h200 try alone cost 180); a call into a cooling pool 15 s (once 90 s, 2026-12-21 15:37 UTC); below about
# 330 s left a call is refused with "too little device-machine time is left" and still costs 90 s, even where
# status says can_start_another (2026-12-20, at 284 s left; 2026-12-21, at 309 s): stop calling there.
# TESTS_K: a pytest -k expression for the tests stage; KEEP (default /tmp/keep): a folder on the machine that keeps
# the sweep's JSON for a later call ($OUT is emptied each call).
# AB_TREE names an older tree for a before/after first (below; AB_LIMIT 75 s a tree). Limits (s): TESTS_LIMIT 170, SWEEP_LIMIT 270, SORT_KEYS_LIMIT 60, PROFILE_LIMIT 60, BENCH_LIMIT 250, EVAL_LIMIT 100
# (910 s in all: more than one call's 600 s, so a sitting splits them, e.g. SKIP_BENCH=1 SKIP_EVAL=1 in call 2 and
# SKIP_TESTS=1 SKIP_SWEEP=1 SKIP_SORT_KEYS=1 SKIP_PROFILE=1 in call 3); SKIP_<STAGE>=1 leaves a stage out;
# SWEEP_ARGS names the sweep's variants (e.g. "--variants base P base"); BENCH_ARGS narrows the bench, e.g. "--views 64 512 --resolutions 64x48 --scenes field --samples 64 --horizons 8 --tasks".
# gsplat compiles in the background from call 1 (about 75 s on 16 cores); the bench, third, finds it built.
# Writes 8 files under $OUT (the device machine sends back about 8 a call: 2026-12-15 it left out the rest).
# COMPACT=1: a sitting of one call for a short budget (about 330 s of limits): the render and MPC tests, the sweep's
# open decisions (base G,c80 G,F,D,c80,M G,F,c72,M base), the profile; no sort-key A/B, bench or eval (each still settable as above).
set -u
if [ -n "${COMPACT:-}" ]; then
    : "${TEST_FILES:=tests/test_render.py tests/test_mpc.py}" "${TESTS_LIMIT:=90}" "${SWEEP_LIMIT:=180}" "${PROFILE_LIMIT:=50}"
    : "${SWEEP_ARGS:=--variants base G,c80 G,F,D,c80,M G,F,c72,M base}" "${SKIP_SORT_KEYS:=1}" "${SKIP_BENCH:=1}" "${SKIP_EVAL:=1}"
fi
export PYTHONUNBUFFERED=1 OUT=${OUT:-/tmp/gpu} BEINGS_CACHE_DIR=${BEINGS_CACHE_DIR:-/tmp/beings-cache}
export WARP_CACHE_PATH=${WARP_CACHE_PATH:-/tmp/warp-cache}  # call 1 copies the prebuilt kernels there (tools/device_kernel_cache.py)
mkdir -p "$OUT"
{ date -u; nvidia-smi -L; python3 -c "import warp, torch; print('warp', warp.__version__, 'torch', torch.__version__)"; } 2>&1 | tee "$OUT/card.txt"
# The kernel modules' load times (a prebuilt module loads in well under a second; the splat module compiles in
# about 25 s) and, at the end, the builds the prebuilt cache lacked (what Warp compiled into it during this call)
ls "$WARP_CACHE_PATH"/*/ 2>/dev/null | sort > /tmp/cache_before.txt
python3 -c "import time, warp as wp; wp.init(); from beings_warp.kernels import composite, descriptors, mpc, splat
for m in (splat, composite, descriptors, mpc): t = time.perf_counter(); wp.load_module(m, device='cuda:0'); print(f'load {m.__name__}: {time.perf_counter() - t:.2f} s')" 2>&1 | grep "^load" | tee -a "$OUT/card.txt"
trap '{ echo "== compiled in this call (the prebuilt cache lacked them):"; ls "$WARP_CACHE_PATH"/*/ 2>/dev/null | sort | comm -13 /tmp/cache_before.txt -; } >> "$OUT/card.txt"' EXIT

stage() {  # stage NAME SECONDS LOG COMMAND...
    local name=$1 limit=$2 log=$3
    shift 3
    echo "== $name (limit ${limit}s)" | tee -a "$OUT/card.txt"
    local t0=$SECONDS
    timeout -s INT -k 15 "$limit" "$@" 2>&1 | grep -v "CUDA warning" > "$log"  # (SIGINT: pytest reports its failures so far)
    echo "== $name: exit ${PIPESTATUS[0]}, $((SECONDS - t0)) s" | tee -a "$OUT/card.txt"
    tail -n "${TAIL:-20}" "$log"
}

# AB_TREE=.ab/<commit> (an older tree, archived as tools/gpu_ab.sh's header says, carried in call 2): first,
# tools/gpu_ab.sh's before/after of the headline render and the MPC step, that tree then this one (its logs in ab.txt).
if [ -n "${AB_TREE:-}" ]; then
    echo "== ab $AB_TREE (limit $((2 * ${AB_LIMIT:-75}))s)" | tee -a "$OUT/card.txt"
    OUT=/tmp/ab SKIP_TESTS=1 REPEATS=5 PROFILE_LIMIT="${AB_LIMIT:-75}" bash tools/gpu_ab.sh "$AB_TREE" > "$OUT/ab.txt" 2>&1
    cat /tmp/ab/prof_*.txt >> "$OUT/ab.txt" 2>/dev/null
    head -n 24 "$OUT/ab.txt"
fi
# GPU Warp builds carry no CPU compiler: the tests run on cuda alone there.
[ -z "${SKIP_TESTS:-}" ] && TAIL=6 stage tests "${TESTS_LIMIT:-170}" "$OUT/tests.txt" env BEINGS_TEST_DEVICES=cuda python3 -m pytest -q -p no:cacheprovider \
    ${TEST_FILES:-tests} ${TESTS_K:+-k "$TESTS_K"} -o addopts="" --tb=short -rfE
if [ -z "${SKIP_SWEEP:-}" ]; then
    TAIL=14 stage sweep "${SWEEP_LIMIT:-270}" "$OUT/sweep.txt" python3 tools/register_sweep.py --device cuda --repeats 5 ${SWEEP_ARGS:-} --out "$OUT/sweep.json"
    mkdir -p "${KEEP:-/tmp/keep}" && cp "$OUT/sweep.json" "${KEEP:-/tmp/keep}/" 2>/dev/null
fi
if [ -z "${SKIP_SORT_KEYS:-}" ]; then  # its log joins sweep.txt (a call returns about 8 files)
    TAIL=5 stage sort-keys "${SORT_KEYS_LIMIT:-60}" /tmp/sort_keys.txt python3 tools/sort_keys_ab.py --device cuda --views 512 --lod 0 --tile-size 8 --repeats 3
    cat /tmp/sort_keys.txt >> "$OUT/sweep.txt" 2>/dev/null
fi
[ -z "${SKIP_PROFILE:-}" ] && TAIL=14 stage profile "${PROFILE_LIMIT:-60}" "$OUT/profile.txt" python3 tools/gpu_profile.py --device cuda --tile-sizes 8 --repeats 5 \
    --out "$OUT/profile.json"
# BENCH_VARIANT (e.g. fastest:/tmp/keep/sweep.json, the sweep's fastest of this call): the bench with that variant
# installed (tools/with_variant.py), so one call sweeps and then benches what the sweep found fastest.
bench_cli=(python3 -m beings_warp.cli)
[ -n "${BENCH_VARIANT:-}" ] && bench_cli=(python3 tools/with_variant.py "$BENCH_VARIANT")
[ -z "${SKIP_BENCH:-}" ] && TAIL=70 stage bench "${BENCH_LIMIT:-250}" "$OUT/bench.txt" "${bench_cli[@]}" bench --device cuda \
    --repeats 3 --loop-views 8 ${BENCH_ARGS:-} --out "$OUT/bench.json"
if [ -z "${SKIP_EVAL:-}" ]; then
    TAIL=6 stage eval "${EVAL_LIMIT:-100}" /tmp/eval.txt python3 -m beings_warp.cli eval --device cuda \
        --methods 3DGS+BEINGS --trials "${EVAL_TRIALS:-3}" --out /tmp/eval-cuda
    cp /tmp/eval-cuda/table.md "$OUT/eval_table.md" 2>/dev/null
fi
true
