// Fused selective scan (S6) for CPUs, forward and backward.
//
// The chunked backend materialises (length, dim, state) tensors for the decays, the drives and
// every state; at d_state 16 those dominate training time and memory. Here the recurrence runs
// over one sequence at a time with its state in cache, vectorised over channels. The forward
// pass keeps the state every kSegment steps; the backward pass recomputes one segment at a time
// from it, then runs the adjoint recurrence backwards in time.
//
// Every sequence (b, g) reads its tokens in its own order: scan step t of group g is token
// order[g][t]. Inputs are in token order and may be shared by all groups (LiteSS2D's one core
// for four directions), so no reordered copies are made. Outputs and gradients are per group,
// in token order; the caller sums over groups where inputs were shared. A group may scan fewer
// steps than there are tokens (a strided scan visits a quarter of them); the tokens it never
// visits get zero outputs and gradients.
//
// Layouts (row-major, contiguous):
//   delta, drive:  (batch, 1 | groups, length, dim)   drive = delta * u
//   B, C:          (batch, 1 | groups, length, state)
//   A:             (1 | groups, state, dim)
//   order:         (groups, steps) int64, steps <= length
//   y, grads:      (batch, groups, length, dim | state)
//   checkpoints:   (batch, groups, segments, state, dim)
#include <torch/extension.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace {

constexpr int64_t kSegment = 64;

struct Shape {
  int64_t batch, groups, input_groups, a_groups, length, steps, dim, state, segments;
};

// Pointers to one sequence's inputs; row(t) is the token its scan step t reads.
template <typename T>
struct Sequence {
  const T *delta, *drive, *B, *C, *A;
  const int64_t* order;
  int64_t dim, state;
  int64_t token(int64_t t) const { return order[t]; }
};

template <typename T>
Sequence<T> sequence(const T* delta, const T* drive, const T* A, const T* B, const T* C, const int64_t* order,
                     const Shape& shape, int64_t b, int64_t g) {
  const int64_t gi = shape.input_groups > 1 ? g : 0, ga = shape.a_groups > 1 ? g : 0;
  const int64_t rows = (b * shape.input_groups + gi) * shape.length;
  return Sequence<T>{delta + rows * shape.dim,
                     drive + rows * shape.dim,
                     B + rows * shape.state,
                     C + rows * shape.state,
                     A + ga * shape.state * shape.dim,
                     order + g * shape.steps,
                     shape.dim,
                     shape.state};
}

template <typename T>
void scan_forward_kernel(const T* delta, const T* drive, const T* A, const T* B, const T* C, const int64_t* order,
                         T* y, T* checkpoints, const Shape& shape) {
  const int64_t L = shape.length, D = shape.dim, N = shape.state;
  at::parallel_for(0, shape.batch * shape.groups, 1, [&](int64_t begin, int64_t end) {
    std::vector<T> h(N * D);
    for (int64_t s = begin; s < end; ++s) {
      const auto seq = sequence(delta, drive, A, B, C, order, shape, s / shape.groups, s % shape.groups);
      T* ys = y + s * L * D;
      std::fill(h.begin(), h.end(), T(0));
      for (int64_t t = 0; t < shape.steps; ++t) {
        if (t % kSegment == 0) {
          std::copy(h.begin(), h.end(), checkpoints + (s * shape.segments + t / kSegment) * N * D);
        }
        const int64_t token = seq.token(t);
        const T* dt = seq.delta + token * D;
        const T* x = seq.drive + token * D;
        T* yt = ys + token * D;
        std::fill(yt, yt + D, T(0));
        for (int64_t n = 0; n < N; ++n) {
          const T b = seq.B[token * N + n], c = seq.C[token * N + n];
          const T* An = seq.A + n * D;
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
                          const int64_t* order, const T* checkpoints, T* grad_delta, T* grad_drive, T* grad_A_part,
                          T* grad_B, T* grad_C, const Shape& shape) {
  const int64_t L = shape.length, D = shape.dim, N = shape.state, ND = N * D;
  at::parallel_for(0, shape.batch * shape.groups, 1, [&](int64_t begin, int64_t end) {
    std::vector<T> states((kSegment + 1) * ND), decays(kSegment * ND), grad_h(ND);
    for (int64_t s = begin; s < end; ++s) {
      const auto seq = sequence(delta, drive, A, B, C, order, shape, s / shape.groups, s % shape.groups);
      const T* gys = grad_y + s * L * D;
      T* g_delta = grad_delta + s * L * D;
      T* g_drive = grad_drive + s * L * D;
      T* g_B = grad_B + s * L * N;
      T* g_C = grad_C + s * L * N;
      T* g_A = grad_A_part + s * ND;
      std::fill(grad_h.begin(), grad_h.end(), T(0));
      std::fill(g_A, g_A + ND, T(0));
      for (int64_t segment = shape.segments - 1; segment >= 0; --segment) {
        const int64_t t0 = segment * kSegment, t1 = std::min(shape.steps, t0 + kSegment);
        // Recompute this segment's decays and states from its checkpoint.
        const T* checkpoint = checkpoints + (s * shape.segments + segment) * ND;
        std::copy(checkpoint, checkpoint + ND, states.begin());
        for (int64_t t = t0; t < t1; ++t) {
          const int64_t token = seq.token(t), k = t - t0;
          const T* dt = seq.delta + token * D;
          const T* x = seq.drive + token * D;
          for (int64_t n = 0; n < N; ++n) {
            const T b = seq.B[token * N + n];
            const T* An = seq.A + n * D;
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
          const int64_t token = seq.token(t), k = t - t0;
          const T* dt = seq.delta + token * D;
          const T* x = seq.drive + token * D;
          const T* gy = gys + token * D;
          T* g_dt = g_delta + token * D;
          T* g_x = g_drive + token * D;
          std::fill(g_dt, g_dt + D, T(0));
          std::fill(g_x, g_x + D, T(0));
          for (int64_t n = 0; n < N; ++n) {
            const T b = seq.B[token * N + n], c = seq.C[token * N + n];
            const T* An = seq.A + n * D;
            const T* previous = states.data() + k * ND + n * D;
            const T* current = states.data() + (k + 1) * ND + n * D;
            const T* a = decays.data() + k * ND + n * D;
            T* gh = grad_h.data() + n * D;
            T* gA = g_A + n * D;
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
            g_B[token * N + n] = sum_b;
            g_C[token * N + n] = sum_c;
          }
        }
      }
    }
  });
}

Shape shape_of(const at::Tensor& delta, const at::Tensor& A, const at::Tensor& order) {
  TORCH_CHECK(delta.dim() == 4 && A.dim() == 3 && order.dim() == 2, "expected 4-d delta, 3-d A, 2-d order");
  TORCH_CHECK(order.scalar_type() == at::kLong, "order must be int64");
  const int64_t length = delta.size(2), steps = order.size(1);
  TORCH_CHECK(steps <= length, "order has more steps than there are tokens");
  return Shape{delta.size(0), order.size(0), delta.size(1), A.size(0), length, steps, delta.size(3), A.size(1),
               (steps + kSegment - 1) / kSegment};
}

// Outputs for every token: zero-filled where some tokens are never visited.
at::Tensor per_token(const Shape& shape, int64_t last, const at::Tensor& like) {
  const std::vector<int64_t> size{shape.batch, shape.groups, shape.length, last};
  return shape.steps < shape.length ? at::zeros(size, like.options()) : at::empty(size, like.options());
}

std::vector<at::Tensor> scan_forward(const at::Tensor& delta, const at::Tensor& drive, const at::Tensor& A,
                                     const at::Tensor& B, const at::Tensor& C, const at::Tensor& order) {
  const Shape shape = shape_of(delta, A, order);
  auto y = per_token(shape, shape.dim, delta);
  auto checkpoints =
      at::empty({shape.batch, shape.groups, shape.segments, shape.state, shape.dim}, delta.options());
  AT_DISPATCH_FLOATING_TYPES(delta.scalar_type(), "selective_scan_forward", [&] {
    scan_forward_kernel<scalar_t>(delta.data_ptr<scalar_t>(), drive.data_ptr<scalar_t>(), A.data_ptr<scalar_t>(),
                                  B.data_ptr<scalar_t>(), C.data_ptr<scalar_t>(), order.data_ptr<int64_t>(),
                                  y.data_ptr<scalar_t>(), checkpoints.data_ptr<scalar_t>(), shape);
  });
  return {y, checkpoints};
}

std::vector<at::Tensor> scan_backward(const at::Tensor& grad_y, const at::Tensor& delta, const at::Tensor& drive,
                                      const at::Tensor& A, const at::Tensor& B, const at::Tensor& C,
                                      const at::Tensor& order, const at::Tensor& checkpoints) {
  const Shape shape = shape_of(delta, A, order);
  auto grad_delta = per_token(shape, shape.dim, delta), grad_drive = per_token(shape, shape.dim, delta);
  auto grad_B = per_token(shape, shape.state, delta), grad_C = per_token(shape, shape.state, delta);
  auto grad_A_part = at::empty({shape.batch, shape.groups, shape.state, shape.dim}, delta.options());
  AT_DISPATCH_FLOATING_TYPES(delta.scalar_type(), "selective_scan_backward", [&] {
    scan_backward_kernel<scalar_t>(
        grad_y.data_ptr<scalar_t>(), delta.data_ptr<scalar_t>(), drive.data_ptr<scalar_t>(), A.data_ptr<scalar_t>(),
        B.data_ptr<scalar_t>(), C.data_ptr<scalar_t>(), order.data_ptr<int64_t>(), checkpoints.data_ptr<scalar_t>(),
        grad_delta.data_ptr<scalar_t>(), grad_drive.data_ptr<scalar_t>(), grad_A_part.data_ptr<scalar_t>(),
        grad_B.data_ptr<scalar_t>(), grad_C.data_ptr<scalar_t>(), shape);
  });
  return {grad_delta, grad_drive, grad_A_part, grad_B, grad_C};
}

}  // namespace

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("forward", &scan_forward, "selective scan forward (CPU)");
  m.def("backward", &scan_backward, "selective scan backward (CPU)");
}
