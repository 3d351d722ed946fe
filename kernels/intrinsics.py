"""Device intrinsics the kernels share, each with its CPU fallback (`wp.func_native` snippets: the CUDA
built-in in a CUDA build, plain C++ on a CPU): a float's bits as an int and back, bit scans and counts, warp
votes and maxima, and a block's barrier that ANDs its threads' flags.
"""

import warp as wp


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __int_as_float(w);
#else
float f;
memcpy(&f, &w, sizeof(f));
return f;
#endif
""")
def int_bits_as_float(w: int) -> float:
    """The float whose 32 bits are w's (a reinterpretation, no conversion)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __float_as_int(f);
#else
int w;
memcpy(&w, &f, sizeof(w));
return w;
#endif
""")
def float_bits_as_int(f: float) -> int:
    """The int whose 32 bits are f's: `int_bits_as_float` undone."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __ffsll(static_cast<long long>(m)) - 1;
#else
return __builtin_ctzll(m);
#endif
""")
def lowest_set_bit64(m: wp.uint64) -> int:
    """The index of the lowest set bit of a 64-bit m (m != 0): CUDA's __ffsll - 1, a CPU's count of trailing zeros."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __popcll(m);
#else
return __builtin_popcountll(m);
#endif
""")
def bit_count64(m: wp.uint64) -> int:
    """How many bits of m are set."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 800
return static_cast<int>(__reduce_max_sync(__activemask(), static_cast<unsigned int>(c)));
#else
return c;
#endif
""")
def warp_max(c: int) -> int:
    """The largest c (>= 0) over the converged lanes of the calling thread's warp (CUDA, sm_80 and later: one
    redux.sync); a CPU thread's, or an older GPU's, own c. A loop run this many times by every lane of a warp,
    each lane masking the runs past its own c, does what each lane's own c runs would, with the lanes in step."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
const unsigned int lanes = min(32u, blockDim.x - (threadIdx.x & ~31u));
return static_cast<int>(__ballot_sync(lanes >= 32u ? 0xffffffffu : (1u << lanes) - 1u, p != 0));
#else
return p != 0 ? 1 : 0;
#endif
""")
def warp_ballot(p: int) -> int:
    """Bit l set where p != 0 on lane l of the calling thread's warp (CUDA: one vote.ballot over every lane the
    block gives the warp, which waits for them all: call it where every one of them does); a CPU thread is a
    warp of one lane (bit 0: its own p)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return true;
#else
return false;
#endif
""")
def cuda_build() -> bool:
    """True in a CUDA build, false in a CPU one (with or without cooperative blocks): a compile-time branch for
    warp-level code the CPU has no equivalent of (the compiler drops the other side)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __syncthreads_and(p != 0) != 0;
#else
return p != 0;
#endif
""")
def block_all(p: int) -> bool:
    """Whether p != 0 on every thread of the block (CUDA: one barrier that ANDs, bar.red.and; every thread of the
    block must call it); a CPU thread's own p (CPU builds use a block sum instead: `block_done`)."""
    ...


@wp.func
def block_done(done: int) -> bool:
    """Whether done != 0 on every thread of the block: on CUDA `block_all` (one barrier), on a CPU a block sum
    (a thread alone, or Warp's cooperative CPU blocks). A barrier either way: every thread of the block calls it."""
    if cuda_build():
        return block_all(done)
    return wp.tile_sum(wp.tile(done))[0] == wp.block_dim()


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return false;
#else
return dim == 1;
#endif
""")
def thread_alone(dim: int) -> bool:
    """Whether a thread is its own block (`dim`: wp.block_dim()): a CPU launch without cooperative blocks; false
    in a CUDA build, where the compiler then drops the single-thread path."""
    ...
