"""Every Warp kernel module of the package compiles for a CUDA card (sm_90, as the H100 and H200), with
Warp's bundled NVRTC, on a machine without a GPU: a CUDA-only compile error (in code the CPU build never
sees, such as the shared-memory compositor's tile loads) shows up in CI, not first on a scarce GPU."""

import pytest
import warp as wp

from beings_warp.kernels import descriptors, mpc, splat

ARCH = 90


def _nvrtc_archs() -> set[int]:
    wp.init()
    import warp._src.context as context  # the runtime's list is not public API; absent, the test skips

    return set(getattr(getattr(context, "runtime", None), "nvrtc_supported_archs", ()) or ())


def _kernel_modules() -> dict[str, object]:
    mods = {m.__name__: m for m in (splat, descriptors, mpc)}
    for pixels in (64, 256):  # the shared compositor's per-tile-size kernels (8x8 and 16x16 tiles)
        mods[f"composite_shared_{pixels}"] = splat.composite_shared(pixels).module
    mods["composite_shared_64_r64"] = splat.composite_shared(64, max_registers=64).module  # a register budget
    mods["cell_histograms_8"] = descriptors.cell_histograms(8).module  # the default orientation bins
    return mods


@pytest.mark.parametrize("name", list(_kernel_modules()))
def test_kernels_compile_for_cuda(name):
    if ARCH not in _nvrtc_archs():
        pytest.skip(f"this Warp build's NVRTC cannot target sm_{ARCH}")
    paths = wp.compile_aot_module(_kernel_modules()[name], arch=ARCH, use_ptx=False)
    assert paths and all(p.exists() and p.stat().st_size > 1000 and p.name.endswith(f"sm{ARCH}.cubin") for p in paths), paths
