// The float dense-layer products and Adam update of mlp_kernels.cpp on Google Highway (mlp_simd.cpp), each call
// dispatched to the best target the CPU supports. Plain pointers: matrices column-major with their leading
// dimensions in floats, samples are columns, weights (out x in); no Eigen, since mlp_simd.cpp is compiled for
// the baseline ISA (CMakeLists.txt) and an inline Eigen function compiled there and at -march=native would be
// merged by the linker.
#pragma once

#include <cstddef>

namespace qshape::kernels::simd {

using Index = std::ptrdiff_t;

// y = W x + b (no b if b is null), then ReLU if relu.
void dense_forward(float* y, Index ldy, const float* w, Index ldw, const float* x, Index ldx, const float* b,
                   Index out, Index in, Index batch, bool relu);

// dW [+]= dy x^T and db [+]= row sums of dy (dW's leading dimension lddw).
void dense_param_grad(float* dw, Index lddw, float* db, const float* dy, Index lddy, const float* x, Index ldx,
                      Index out, Index in, Index batch, bool accumulate);

// dx = W^T dy, then zeroed where x is not > 0 unless x is null.
void dense_input_grad(float* dx, Index lddx, const float* w, Index ldw, const float* dy, Index lddy,
                      const float* x, Index ldx, Index out, Index in, Index batch);

struct AdamScalars {
  float beta1, beta2, one_minus_beta1, one_minus_beta2, neg_step, eps;
};

// One Adam pass over n parameters; the caller sets the floating-point mode.
void adam_update(float* p, float* m, float* v, const float* g, const AdamScalars& c, Index n);

}  // namespace qshape::kernels::simd
