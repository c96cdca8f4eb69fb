// Fused selective scan (S6) for CPUs, forward and backward.
//
// The chunked backend materialises (length, dim, state) tensors for the decays, the drives and
// every state; at d_state 16 those dominate training time and memory. Here the recurrence runs
// over one sequence at a time with its state in cache, vectorised over channels. The forward
// pass keeps the state every kSegment steps; the backward pass recomputes one segment at a time
// from it, then runs the adjoint recurrence backwards in time.
//
// Layouts (row-major, contiguous):
//   delta, drive, y: (sequences, length, dim)      drive = delta * u
//   A:               (a_groups, state, dim)        sequence s uses A[s % groups] when a_groups > 1
//   B, C:            (sequences, length, state)
//   checkpoints:     (sequences, segments, state, dim)
#include <torch/extension.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace {

constexpr int64_t kSegment = 64;

struct Shape {
  int64_t sequences, groups, a_groups, length, dim, state, segments;
};

template <typename T>
const T* a_for(const T* A, const Shape& shape, int64_t s) {
  return A + (shape.a_groups > 1 ? s % shape.groups : 0) * shape.state * shape.dim;
}

template <typename T>
void scan_forward_kernel(const T* delta, const T* drive, const T* A, const T* B, const T* C, T* y, T* checkpoints,
                         const Shape& shape) {
  const int64_t L = shape.length, D = shape.dim, N = shape.state;
  at::parallel_for(0, shape.sequences, 1, [&](int64_t begin, int64_t end) {
    std::vector<T> h(N * D);
    for (int64_t s = begin; s < end; ++s) {
      std::fill(h.begin(), h.end(), T(0));
      const T* As = a_for(A, shape, s);
      for (int64_t t = 0; t < L; ++t) {
        if (t % kSegment == 0) {
          std::copy(h.begin(), h.end(), checkpoints + (s * shape.segments + t / kSegment) * N * D);
        }
        const int64_t row = s * L + t;
        const T* dt = delta + row * D;
        const T* x = drive + row * D;
        T* yt = y + row * D;
        std::fill(yt, yt + D, T(0));
        for (int64_t n = 0; n < N; ++n) {
          const T b = B[row * N + n], c = C[row * N + n];
          const T* An = As + n * D;
          T* hn = h.data() + n * D;
#pragma omp simd
          for (int64_t i = 0; i < D; ++i) {
            const T value = std::exp(dt[i] * An[i]) * hn[i] + x[i] * b;
            hn[i] = value;
            yt[i] += c * value;
          }
        }
      }
    }
  });
}

template <typename T>
void scan_backward_kernel(const T* grad_y, const T* delta, const T* drive, const T* A, const T* B, const T* C,
                          const T* checkpoints, T* grad_delta, T* grad_drive, T* grad_A_part, T* grad_B, T* grad_C,
                          const Shape& shape) {
  const int64_t L = shape.length, D = shape.dim, N = shape.state, ND = N * D;
  at::parallel_for(0, shape.sequences, 1, [&](int64_t begin, int64_t end) {
    std::vector<T> states((kSegment + 1) * ND), decays(kSegment * ND), grad_h(ND);
    for (int64_t s = begin; s < end; ++s) {
      std::fill(grad_h.begin(), grad_h.end(), T(0));
      const T* As = a_for(A, shape, s);
      T* grad_As = grad_A_part + s * ND;
      std::fill(grad_As, grad_As + ND, T(0));
      for (int64_t segment = shape.segments - 1; segment >= 0; --segment) {
        const int64_t t0 = segment * kSegment, t1 = std::min(L, t0 + kSegment);
        // Recompute this segment's decays and states from its checkpoint.
        std::copy(checkpoints + (s * shape.segments + segment) * ND,
                  checkpoints + (s * shape.segments + segment + 1) * ND, states.begin());
        for (int64_t t = t0; t < t1; ++t) {
          const int64_t row = s * L + t, k = t - t0;
          const T* dt = delta + row * D;
          const T* x = drive + row * D;
          for (int64_t n = 0; n < N; ++n) {
            const T b = B[row * N + n];
            const T* An = As + n * D;
            const T* previous = states.data() + k * ND + n * D;
            T* current = states.data() + (k + 1) * ND + n * D;
            T* a = decays.data() + k * ND + n * D;
#pragma omp simd
            for (int64_t i = 0; i < D; ++i) {
              a[i] = std::exp(dt[i] * An[i]);
              current[i] = a[i] * previous[i] + x[i] * b;
            }
          }
        }
        // The adjoint: g_t = dL/dh_t = C_t dy_t + decay_{t+1} g_{t+1}.
        for (int64_t t = t1 - 1; t >= t0; --t) {
          const int64_t row = s * L + t, k = t - t0;
          const T* dt = delta + row * D;
          const T* x = drive + row * D;
          const T* gy = grad_y + row * D;
          T* g_dt = grad_delta + row * D;
          T* g_x = grad_drive + row * D;
          std::fill(g_dt, g_dt + D, T(0));
          std::fill(g_x, g_x + D, T(0));
          for (int64_t n = 0; n < N; ++n) {
            const T b = B[row * N + n], c = C[row * N + n];
            const T* An = As + n * D;
            const T* previous = states.data() + k * ND + n * D;
            const T* current = states.data() + (k + 1) * ND + n * D;
            const T* a = decays.data() + k * ND + n * D;
            T* gh = grad_h.data() + n * D;
            T* gA = grad_As + n * D;
            T sum_b = 0, sum_c = 0;
#pragma omp simd reduction(+ : sum_b, sum_c)
            for (int64_t i = 0; i < D; ++i) {
              const T g = gh[i] + gy[i] * c;
              sum_c += gy[i] * current[i];
              sum_b += g * x[i];
              g_x[i] += g * b;
              const T g_exponent = g * previous[i] * a[i];  // dL/d(delta * A)
              g_dt[i] += g_exponent * An[i];
              gA[i] += g_exponent * dt[i];
              gh[i] = g * a[i];
            }
            grad_B[row * N + n] = sum_b;
            grad_C[row * N + n] = sum_c;
          }
        }
      }
    }
  });
}

Shape shape_of(const at::Tensor& delta, const at::Tensor& A, const at::Tensor& B, int64_t groups) {
  TORCH_CHECK(delta.dim() == 3 && A.dim() == 3 && B.dim() == 3, "expected 3-d delta, A and B");
  const int64_t length = delta.size(1);
  return Shape{delta.size(0), groups, A.size(0), length, delta.size(2), A.size(1),
               (length + kSegment - 1) / kSegment};
}

std::vector<at::Tensor> scan_forward(const at::Tensor& delta, const at::Tensor& drive, const at::Tensor& A,
                                     const at::Tensor& B, const at::Tensor& C, int64_t groups) {
  const Shape shape = shape_of(delta, A, B, groups);
  auto y = at::empty_like(delta);
  auto checkpoints = at::empty({shape.sequences, shape.segments, shape.state, shape.dim}, delta.options());
  AT_DISPATCH_FLOATING_TYPES(delta.scalar_type(), "selective_scan_forward", [&] {
    scan_forward_kernel<scalar_t>(delta.data_ptr<scalar_t>(), drive.data_ptr<scalar_t>(), A.data_ptr<scalar_t>(),
                                  B.data_ptr<scalar_t>(), C.data_ptr<scalar_t>(), y.data_ptr<scalar_t>(),
                                  checkpoints.data_ptr<scalar_t>(), shape);
  });
  return {y, checkpoints};
}

std::vector<at::Tensor> scan_backward(const at::Tensor& grad_y, const at::Tensor& delta, const at::Tensor& drive,
                                      const at::Tensor& A, const at::Tensor& B, const at::Tensor& C,
                                      const at::Tensor& checkpoints, int64_t groups) {
  const Shape shape = shape_of(delta, A, B, groups);
  auto grad_delta = at::empty_like(delta);
  auto grad_drive = at::empty_like(drive);
  auto grad_A_part = at::empty({shape.sequences, shape.state, shape.dim}, delta.options());
  auto grad_B = at::empty_like(B);
  auto grad_C = at::empty_like(C);
  AT_DISPATCH_FLOATING_TYPES(delta.scalar_type(), "selective_scan_backward", [&] {
    scan_backward_kernel<scalar_t>(grad_y.data_ptr<scalar_t>(), delta.data_ptr<scalar_t>(),
                                   drive.data_ptr<scalar_t>(), A.data_ptr<scalar_t>(), B.data_ptr<scalar_t>(),
                                   C.data_ptr<scalar_t>(), checkpoints.data_ptr<scalar_t>(),
                                   grad_delta.data_ptr<scalar_t>(), grad_drive.data_ptr<scalar_t>(),
                                   grad_A_part.data_ptr<scalar_t>(), grad_B.data_ptr<scalar_t>(),
                                   grad_C.data_ptr<scalar_t>(), shape);
  });
  return {grad_delta, grad_drive, grad_A_part, grad_B, grad_C};
}

}  // namespace

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("forward", &scan_forward, "selective scan forward (CPU)");
  m.def("backward", &scan_backward, "selective scan backward (CPU)");
}
