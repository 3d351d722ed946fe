#!/usr/bin/env bash
# A GPU sitting on this project's device machines: CUDA, PyTorch, NumPy, SciPy, OpenCV and pytest there, but no
# warp-lang, no network, and at most 64 MiB carried a call (the working tree counted in). warp-lang travels in two
# halves of about 40 MB, so a sitting is two calls within 30 s of each other (the first half waits in /tmp, which a
# warm machine keeps), then as many calls as the work needs while the machine stays warm.
#
#   Here, once (about 2 min; the venv's warp-lang is the version packed):
#       bash tools/gpu_sitting.sh prepare
#     writes .device-warp/a (warp's first half and the wheels the machine lacks: plyfile, tyro, docstring-parser,
#     typeguard) and .device-warp/b (the second half and the sm_90 kernel cache of tools/device_kernel_cache.py, so
#     the first launches load instead of compiling), and prints what each call will carry.
#   Call 1, carry [".device-warp/a"]:                 bash tools/gpu_sitting.sh one
#     keeps the first half in /tmp/sitting, installs the wheels into /tmp/site, prints the card (nvidia-smi -L).
#   Call 2 within 30 s, carry [".device-warp/b"]:     JOBS="tests test-split" bash tools/gpu_sitting.sh two
#     unpacks warp into /tmp/site and the kernel cache into /tmp/warp-cache, then runs JOBS.
#   Later calls on the warm machine, no carry:        JOBS=test-split bash tools/gpu_sitting.sh again
#
# JOBS, run in order, each until its limit or the call's deadline (CALL_LIMIT, default 570 s from the command's start,
# inside the 600 s a call may run), whatever each wrote copied under $OUT as it ends:
#   tests       BEINGS_TEST_DEVICES=cuda pytest TEST_FILES (default tests) under TESTS_LIMIT (default 400 s), through
#               tools/gpu_checks.sh ($OUT/tests.txt, $OUT/card.txt).
#   test-split  the test split's table (docs/results.md "Test split") resumed in /tmp/test-split, which its first
#               call seeds with the rows of KEEP_METHODS (default: the seven rows that run no last mile) from
#               results/test-gpu-50/episodes.jsonl.gz; `beings eval --device cuda --split test --instances 50
#               --map-changes 0.3 --workers 12` under EVAL_LIMIT (default: what the call has left); $OUT/test-split/
#               gets episodes.jsonl.gz and, once every episode is in, table.md, table.csv and sweep.json. A cut
#               call loses no finished episode: the next call resumes (and a fresh machine resumes from the
#               episodes.jsonl.gz that came back, given as SEED=path/episodes.jsonl.gz in the tree).
# A fresh machine's start takes about 170 s of device time; a failed start 15-250 s.
set -u
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
t0=$SECONDS
deadline=$(( t0 + ${CALL_LIMIT:-570} ))
left() { echo $(( deadline - SECONDS )); }

prepare() {
    local version
    version=$(python -c "import warp; print(warp.__version__)") || { echo "gpu_sitting: no warp-lang in this Python (activate .venv)" >&2; exit 2; }
    WARP_VERSION=$version bash ../shared/device/prepare-warp.sh || exit 2
    mkdir -p .device-warp/a/wheels
    python -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp --platform any \
        -d .device-warp/a/wheels plyfile tyro==1.0.17 docstring-parser typeguard || exit 2
    PYTHONPATH=. python tools/device_kernel_cache.py --out .device-cache >/tmp/gpu_sitting_kernels.log 2>&1 || { tail /tmp/gpu_sitting_kernels.log; exit 2; }
    tail -n 1 /tmp/gpu_sitting_kernels.log
    tar -C .device-cache -cf - "$version" | xz -9 >.device-warp/b/kernels.tar.xz
    local tree
    tree=$( { git ls-files; git ls-files --others --exclude-standard; } | tr '\n' '\0' | du -cb --files0-from=- 2>/dev/null | tail -n 1 | cut -f1)
    for part in a b; do
        local size=$(( tree + $(du -sb .device-warp/$part | cut -f1) ))
        echo "call with .device-warp/$part: $(( size / 1048576 )) MiB of 64"
        [ "$size" -lt $(( 64 * 1048576 )) ] || echo "gpu_sitting: too large to carry" >&2
    done
}

one() {
    mkdir -p /tmp/sitting
    cp .device-warp/a/warp.part.00 /tmp/sitting/ || exit 3
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .device-warp/a/wheels/*.whl || exit 3
    nvidia-smi -L | sed 's/ (UUID.*//'
}

two() {
    [ -s /tmp/sitting/warp.part.00 ] || { echo "gpu_sitting: no /tmp/sitting/warp.part.00: run 'one' on this machine first (within 30 s)" >&2; exit 3; }
    cat /tmp/sitting/warp.part.00 .device-warp/b/warp.part.01 |
        python3 -c "import sys, tarfile; tarfile.open(fileobj=sys.stdin.buffer, mode='r|xz').extractall('/tmp/site')" || exit 3
    mkdir -p /tmp/warp-cache && xz -dc .device-warp/b/kernels.tar.xz | tar -C /tmp/warp-cache -xf - || exit 3
    echo "warp unpacked; kernel cache: $(find /tmp/warp-cache -mindepth 2 -maxdepth 2 | wc -l) modules"
    jobs_run
}

job_tests() {
    local limit=${TESTS_LIMIT:-400}
    [ "$limit" -lt "$(( $(left) - 20 ))" ] || limit=$(( $(left) - 20 ))
    SKIP_PROFILE=1 SKIP_BENCH=1 SKIP_EVAL=1 TESTS_LIMIT=$limit TEST_FILES="${TEST_FILES:-tests}" OUT=$OUT bash tools/gpu_checks.sh
}

job_test_split() {
    local run=/tmp/test-split keep=${KEEP_METHODS:-"VPR+Directly|VPR+FB|Semantic+Directly|Semantic+FB|Semantic+Stubborn|Semantic+Uniformly|BEINGS (paper's J)"}
    if [ ! -e "$run/episodes.jsonl" ]; then
        mkdir -p "$run"
        local seed=${SEED:-results/test-gpu-50/episodes.jsonl.gz}
        KEEP="$keep" ALL=${SEED:+1} python3 -c "
import gzip, json, os, sys
keep = None if os.environ['ALL'] else set(os.environ['KEEP'].split('|'))
n = 0
with gzip.open(sys.argv[1], 'rt') as src, open(sys.argv[2], 'w') as dst:
    for line in src:
        if keep is None or json.loads(line).get('method') in keep:
            dst.write(line); n += 1
print(f'test-split: seeded with {n} episodes of {sys.argv[1]}')" "$seed" "$run/episodes.jsonl" || exit 4
    fi
    local limit=${EVAL_LIMIT:-$(( $(left) - 25 ))}
    [ "$limit" -lt "$(( $(left) - 25 ))" ] || limit=$(( $(left) - 25 ))
    bash tools/stage_package.sh /tmp/pkg "$here"
    echo "== test-split (limit ${limit}s)"
    local t=$SECONDS
    PYTHONUNBUFFERED=1 BEINGS_CACHE_DIR=${BEINGS_CACHE_DIR:-/tmp/beings-cache} WARP_CACHE_PATH=/tmp/warp-cache PYTHONPATH=/tmp/pkg:/tmp/site \
        timeout -s INT -k 15 "$limit" python3 -P -m beings_warp.cli eval --device cuda --split test --instances 50 --map-changes 0.3 \
        --workers "${WORKERS:-12}" --out "$run" 2>&1 | grep -v "CUDA warning" | tail -n 15
    echo "== test-split: $((SECONDS - t)) s, $(wc -l <"$run/episodes.jsonl") episodes"
    mkdir -p "$OUT/test-split"
    gzip -c "$run/episodes.jsonl" >"$OUT/test-split/episodes.jsonl.gz"
    for f in table.md table.csv sweep.json; do [ -e "$run/$f" ] && cp "$run/$f" "$OUT/test-split/"; done
    true
}

jobs_run() {
    export OUT=${OUT:-/tmp/gpu} WARP_CACHE_PATH=/tmp/warp-cache PYTHONPATH=/tmp/site
    mkdir -p "$OUT"
    [ -d /tmp/site/warp ] || { echo "gpu_sitting: no warp in /tmp/site: run 'one' then 'two' on this machine" >&2; exit 3; }
    for job in ${JOBS:-tests}; do
        [ "$(left)" -gt 40 ] || { echo "gpu_sitting: no time left for $job"; break; }
        case $job in
            tests) job_tests ;;
            test-split) job_test_split ;;
            *) echo "gpu_sitting: unknown job $job (tests, test-split)" >&2; exit 2 ;;
        esac
    done
}

case ${1:-} in
    prepare) prepare ;;
    one) one ;;
    two) two ;;
    again) jobs_run ;;
    *) echo "usage: bash tools/gpu_sitting.sh prepare | one | two | again   (the header says what each does)" >&2; exit 2 ;;
esac
