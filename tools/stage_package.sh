#!/usr/bin/env bash
# Lay out the package under DEST as an install does (beings_warp/, with kernels/ as beings_warp/kernels and scenes/ as
# beings_warp/scene_data), for a host where pip cannot install it (no network, no build backend); then
# `PYTHONPATH=DEST` imports it as installed. Run from anywhere:  bash tools/stage_package.sh /tmp/pkg [TREE]
set -euo pipefail
dest=${1:?usage: tools/stage_package.sh DEST [TREE]}
tree=${2:-$(cd "$(dirname "$0")/.." && pwd)}
rm -rf "$dest/beings_warp"
mkdir -p "$dest"
cp -r "$tree/beings_warp" "$dest/beings_warp"
cp -r "$tree/kernels" "$dest/beings_warp/kernels"
cp -r "$tree/scenes" "$dest/beings_warp/scene_data"
find "$dest/beings_warp" -name __pycache__ -prune -exec rm -rf {} +
