// Eigen/Core, included so that GCC 12.0-12.2's false -W(maybe-)uninitialized
// warnings from its own AVX-512 intrinsics (the self-initialised
// _mm512_undefined_* placeholders, GCC bug 105593) stay silent under
// -march=native. The pragma has to cover the first inclusion of
// <immintrin.h>, so include this header before anything else that pulls in
// Eigen or the intrinsics.
#pragma once

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <Eigen/Core>
#pragma GCC diagnostic pop
#else
#include <Eigen/Core>
#endif
