// Splits [0, n) into contiguous chunks run on OpenMP threads. Chunks hold at
// least `min_chunk` items (so that a chunk's work outweighs waking a thread)
// and start on multiples of 64 (a cache line of byte flags). Every item is
// processed exactly once by fn(begin, end); callers keep items independent,
// so results do not depend on the thread count or the split.
#pragma once

#include <omp.h>

#include <algorithm>
#include <cstddef>

namespace qshape::detail {

template <class Fn>
void parallel_chunks(std::size_t n, std::size_t min_chunk, Fn fn) {
  const std::size_t threads = static_cast<std::size_t>(std::max(1, omp_get_max_threads()));
  std::size_t chunk = std::max(min_chunk, (n + threads - 1) / threads);
  chunk = (chunk + 63) / 64 * 64;
  const std::size_t num_chunks = (n + chunk - 1) / chunk;
  if (num_chunks <= 1) {
    fn(std::size_t{0}, n);
    return;
  }
#pragma omp parallel for schedule(static)
  for (std::size_t c = 0; c < num_chunks; ++c) fn(c * chunk, std::min(n, (c + 1) * chunk));
}

}  // namespace qshape::detail
