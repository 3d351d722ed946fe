#!/usr/bin/env bash
# SASS of the Warp kernels built on this machine (GPU machines: Warp there emits PTX, the driver assembles
# it), for reading what the compiler made of a kernel (e.g. the shared compositor under register budgets).
#   bash tools/cuda_sass.sh PATTERN OUTDIR   # every cached module whose folder name matches *PATTERN*
# Per module: OUTDIR/<module>.sass (cuobjdump -sass of ptxas -arch=sm_90), and a line of ptxas -v's
# register/spill figures in OUTDIR/ptxas.txt. Needs ptxas and cuobjdump (/usr/local/cuda/bin).
set -eu
pattern=$1 out=$2
bin=${CUDA_BIN:-/usr/local/cuda/bin}
cache=$(python3 -c "import warp; warp.config.quiet = True; warp.init(); print(warp.config.kernel_cache_dir)" | tail -n 1)
mkdir -p "$out"
for ptx in "$cache"/*"$pattern"*/*.ptx; do
    [ -e "$ptx" ] || { echo "cuda_sass: no PTX matching *$pattern* under $cache" >&2; exit 1; }
    name=$(basename "$(dirname "$ptx")")
    "$bin/ptxas" -arch=sm_90 -v "$ptx" -o "/tmp/$name.cubin" 2>&1 | grep -E "registers|spill" | sed "s/^/$name: /" >> "$out/ptxas.txt"
    "$bin/cuobjdump" -sass "/tmp/$name.cubin" > "$out/$name.sass"
done
cat "$out/ptxas.txt"
