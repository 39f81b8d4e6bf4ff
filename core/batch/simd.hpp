// xsimd (header-only, libxsimd-dev 8.1) for core/batch. xsimd::batch<double> is the widest pack
// the compile flags allow (-march=native: AVX-512 or AVX2; else SSE2/NEON).
//
// GCC 12's AVX-512 intrinsic headers initialise "undefined" registers from themselves
// (`__m512d __Y = __Y;`), which -Wall reports as (maybe-)uninitialized wherever xsimd inlines
// them (GCC PR 105593, fixed in GCC 13). The warnings are attributed to lines of those system
// headers, so silencing them around this include silences exactly them and nothing of ours.
#pragma once
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#include <xsimd/xsimd.hpp>
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif

namespace cvsid::batch {

// The fit kernel's pack (core/batch/group_rodas.hpp): at most 256 bits (4 doubles) even where
// AVX-512 is available. The kernel's step is latency-bound (its sparse elimination is one long
// dependency chain per lane pack), and the AMD EPYC (Zen 4) cores cvsid is measured on execute a
// 512-bit operation as two 256-bit halves: there one patient's fit (K2, T1, T2, full protocol,
// forward differences in 4 lanes) takes 0.65x the CPU time of 8 lanes with central differences,
// at the same iterations and estimates within 0.01 standard errors (docs/benchmarks.md). The
// RODAS4 batch integrator and run_lanes (many instances, one per lane: throughput-bound) keep the
// widest pack.
#if XSIMD_WITH_FMA3_AVX2
using KernelPack = xsimd::batch<double, xsimd::fma3<xsimd::avx2>>;
#elif XSIMD_WITH_AVX2
using KernelPack = xsimd::batch<double, xsimd::avx2>;
#else
using KernelPack = xsimd::batch<double>;
#endif

}  // namespace cvsid::batch
