#!/usr/bin/env bash
# Nsight Compute on the headline render's kernels (512 views of the test field, Hard, at 64x48, the GPU's defaults:
# 8x8 tiles, the shared compositor, chunk 4): speed of light, occupancy, launch figures, warp stalls and memory of
# each launch of chunk_visibility, compact_drawn, count_splats, write_splats and the compositor (COMPOSITOR: auto,
# shared or pixels) of two renders (the first also compiles: compare the second's). Needs ncu (CUDA toolkit) and warp on PYTHONPATH; writes $OUT/ncu_render.txt.
#   [COMPOSITOR=pixels] bash tools/ncu_render.sh [VIEWS]
set -u
OUT=${OUT:-/tmp/ncu}; mkdir -p "$OUT"
NCU=$(command -v ncu || ls /usr/local/cuda/bin/ncu 2>/dev/null | head -1)
[ -n "$NCU" ] || { echo "ncu not found" | tee "$OUT/ncu_render.txt"; exit 1; }
KERNELS=${KERNELS:-"regex:count_splats|write_splats|composite_|chunk_visibility|compact_drawn"}
"$NCU" --kernel-name "$KERNELS" --launch-skip "${SKIP:-0}" --launch-count "${COUNT:-12}" \
    --section SpeedOfLight --section Occupancy --section LaunchStats --section WarpStateStats --section MemoryWorkloadAnalysis \
    --section SchedulerStats python3 - "${1:-512}" "${COMPOSITOR:-auto}" <<'PY' 2>&1 | grep -v "CUDA warning" > "$OUT/ncu_render.txt"
import sys
import warp as wp
from beings_warp.bench import field_views
from beings_warp import Camera, RenderConfig, Renderer
from beings_warp.camera import as_view_matrices
scene, poses = field_views(int(sys.argv[1]))
r = Renderer(scene, Camera.from_fov(64, 48, 90.0), device="cuda", config=RenderConfig(tile_size=8, compositor=sys.argv[2]))
vm = r.view_matrices(as_view_matrices(poses).astype("float32"))
for _ in range(2):
    r.render(vm)
    wp.synchronize()
print("rendered", r.chunk_size, r.config)
PY
tail -n 5 "$OUT/ncu_render.txt"
