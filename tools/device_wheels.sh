#!/usr/bin/env bash
# The pure-Python wheels an offline CUDA host installs (one with CUDA, torch, NumPy, OpenCV and
# pytest but no network, such as this project's GPU machines): gsplat 1.5.3 (the bench's comparison; it compiles its CUDA code there) with its
# dependencies, plyfile (the scenes' PLY reader) and tyro (the `beings` command line). Writes the ignored
# .whl/ (about 9 MB; listed in .git/info/exclude), which a GPU run carries with
# .device-warp/a (made by ../shared/device/prepare-warp.sh).
set -euo pipefail
root=$(git rev-parse --show-toplevel)
grep -qx '/.whl/' "$root/.git/info/exclude" 2>/dev/null || echo '/.whl/' >>"$root/.git/info/exclude"
get() { python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp "$@" -d "$root/.whl"; }
get --platform any gsplat==1.5.3 jaxtyping wadler_lindig rich markdown-it-py mdurl pygments plyfile tyro==1.0.17 \
    docstring-parser typeguard typing-extensions
get --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 ninja
ls "$root/.whl"; du -sh "$root/.whl"
