#!/usr/bin/env bash
# The speed issue's measurements in ONE device call, most needed first (each stage time-limited; a call cut
# short still returns what it wrote under $OUT):
#   1. CUDA tests of the renderer and the MPC (the shared compositor's real blocks, sync-free renders, graphs);
#   2. tools/gpu_profile.py: the headline render per compositor (pixels, shared), the MPC step N = 64, K = 8 full, merged per 0.12 m and with the 1 and 2 px LOD, eager and
#      as a CUDA graph;
#   3. ours (the profile's fastest compositor) against gsplat at 512 views, 64x48, the test field;
#   4. the headline render and the MPC step with older code for a before/after in the same sitting, if .before holds it
#      (here: git archive <commit> beings_warp kernels scenes tools pyproject.toml | tar -x -C .before;
#      .before/ is listed in .git/info/exclude, so name it in carry);
#   5. beings bench (render sweep with gsplat, MPC grid, episodes), last: a call cut short by its limit loses it first.
#
# Procedure on this project's device machine (warp-lang travels in two parts; a path not named in a call's
# carry is removed there, so call 1 copies part a out of the tree):
#   call 1, carry [".device-warp/a", ".whl"]:
#     cp .device-warp/a/warp.part.00 /tmp/wp.part.00; python3 -m pip install -q --no-index --no-deps --no-compile
#     --target /tmp/site .whl/*.whl; (cd /tmp && TORCH_CUDA_ARCH_LIST=9.0 MAX_JOBS=14 PYTHONPATH=/tmp/site setsid
#     nohup python3 -c "from gsplat.cuda._backend import _C" > /tmp/gsplat_build.log 2>&1 &)
#   call 2 at once (a machine stays warm 30 s), carry [".device-warp/b", ".before"]:
#     cat /tmp/wp.part.00 .device-warp/b/warp.part.01 | python3 -c "import sys,tarfile;
#     tarfile.open(fileobj=sys.stdin.buffer, mode='r|xz').extractall('/tmp/site')" &&
#     export PYTHONPATH=/tmp/site:$PWD && bash tools/gpu_sitting.sh
# Shorter sittings: TESTS_LIMIT, PROFILE_LIMIT, PROFILE_ARGS, GSPLAT_LIMIT, BENCH_LIMIT override; SKIP_BEFORE=1, SKIP_BENCH=1.
# At most 8 files come back from $OUT: this writes 8. Limits: tests 100 s, profile 170, gsplat 80, bench 110, before 110.
set -u
export PYTHONUNBUFFERED=1 OUT=${OUT:-/tmp/gpu}
mkdir -p "$OUT"
STAGES="tests" TEST_FILES="tests/test_render.py tests/test_mpc.py tests/test_lod.py" TESTS_LIMIT=${TESTS_LIMIT:-100} bash tools/gpu_session.sh
mv "$OUT/log.txt" "$OUT/log_tests.txt"
STAGES="profile" PROFILE_ARGS=${PROFILE_ARGS:-"--tile-sizes 8 --repeats 5"} PROFILE_LIMIT=${PROFILE_LIMIT:-170} bash tools/gpu_session.sh
cp "$OUT/profile.json" /tmp/profile.json 2>/dev/null
C=$(python3 -c "import json; d = json.load(open('/tmp/profile.json')); print(min(d['render'], key=lambda r: r['wall_ms'])['compositor'])" 2>/dev/null || echo auto)
echo "== gsplat, our compositor $C" | tee -a "$OUT/log.txt"
timeout ${GSPLAT_LIMIT:-80} python3 tools/bench_gsplat.py --device cuda --scenes field --views 512 --resolutions 64x48 --tile-size 8 --compositor "$C" \
    --repeats 5 --loop-views 4 --out "$OUT/gsplat.json" 2>&1 | grep -v "CUDA warning" | tee -a "$OUT/log.txt" | tail -4
mv "$OUT/log.txt" "$OUT/log_first.txt"
if [ -d .before/beings_warp ] && [ -z "${SKIP_BEFORE:-}" ]; then
    {
        for tree in .before .; do  # the render alone, stage split: the sort-key, record and compositor changes since
            echo "== headline render ($tree): 512 views 64x48, 200k room, 8x8 tiles, chunk 4, pixels"
            timeout 25 python3 $tree/tools/bench_headline.py --device cuda --tile-size 8 --chunk-size 4 --compositor pixels \
                --repeats 5 --stages 2>&1 | grep -v "CUDA warning" | tail -2
        done
        for v in "" "--prediction-voxel 0.12"; do
            echo "== before (.before): MPC 64x8 $v"
            BEINGS_CACHE_DIR=/tmp/bc-before timeout 30 python3 .before/tools/bench_mpc.py --device cuda --samples 64 --horizon 8 \
                --tile-size 8 --chunk-size 4 --repeats 5 $v 2>&1 | grep -v "CUDA warning" | tail -3
        done
    } > "$OUT/before.txt" 2>&1
    cat "$OUT/before.txt"
fi
[ -z "${SKIP_BENCH:-}" ] && STAGES="bench" BENCH_LIMIT=${BENCH_LIMIT:-110} BENCH_ARGS=${BENCH_ARGS:-"--views 512 2048 --resolutions 64x48 160x120"} \
    PROFILE=/tmp/profile.json bash tools/gpu_session.sh
