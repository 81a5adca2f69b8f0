// Cache-line aligned storage for the columns the SIMD kernels stream over.
#pragma once

#include <cstddef>
#include <new>
#include <vector>

namespace qshape {

inline constexpr std::size_t kColumnAlignment = 64;

template <class T>
struct AlignedAllocator {
  using value_type = T;
  AlignedAllocator() = default;
  template <class U>
  AlignedAllocator(const AlignedAllocator<U>&) noexcept {}
  T* allocate(std::size_t n) {
    return static_cast<T*>(::operator new(n * sizeof(T), std::align_val_t{kColumnAlignment}));
  }
  void deallocate(T* p, std::size_t) noexcept { ::operator delete(p, std::align_val_t{kColumnAlignment}); }
  template <class U>
  bool operator==(const AlignedAllocator<U>&) const noexcept { return true; }
};

// One contiguous, 64-byte aligned column.
template <class T>
using Column = std::vector<T, AlignedAllocator<T>>;

}  // namespace qshape
