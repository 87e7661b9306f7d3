// The set update of jaxlcs.xcsf.update_set as one XLA FFI call on CPU (jaxlcs.native).
//
// XLA computes the update elementwise over all C rows of the population and keeps the old
// values outside the set, so a step pays for two `pow` passes and four [C, I+1] dot products
// over C rows for action sets of a few hundred. This kernel walks the rows once and computes
// only the set's members, with the same float32 operations in the same order as XLA's CPU code
// for `update_set` (measured on jaxlib 0.10: which products it fuses into their adds, below),
// so its results are equal bit for bit (tests/jaxlcs/test_native.py):
//
// - the dot products p = w . x~ are sums in index order, each product fused into its add
//   (the first one rounded alone);
// - the NLMS step is (P - p) * s with s = (1 / |x~|^2) * eta from the caller, and w + step x~
//   fuses its product into its add; so do the error, action-set size and fitness updates,
//   v + r (target - v), and the fitness's kn * (1 / total) - F;
// - the accuracy is powf(max(eps, eps0) * (1 / eps0), -nu) * alpha: libm's powf is the function
//   XLA's CPU code calls, and its simplifier turns the divisions into products by reciprocals;
// - the fitness update's sum over the population is `numerics.tree_sum`'s pairwise tree over all
//   C rows (zeros outside the set), so it adds in the same order.
//
// No fused multiply-add is left to the compiler (-ffp-contract=off): each is a std::fmaf.

#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

// w . x over p entries in index order, each product after the first fused into its add (the
// order of XLA's [C, P] x [P] dot).
inline float Dot(const float* w, const float* x, int64_t p) {
  float acc = w[0] * x[0];
  for (int64_t j = 1; j < p; ++j) acc = std::fmaf(w[j], x[j], acc);
  return acc;
}

// `numerics.tree_sum` of x[0, n): add the upper half onto the lower one, level by level.
float TreeSum(std::vector<float>& x, int64_t n) {
  if (n == 0) return 0.0f;
  int64_t size = 1;
  while (size < n) size <<= 1;
  while (size > 1) {
    const int64_t half = size / 2;
    if (n > half) {
      for (int64_t i = 0; i < n - half; ++i) x[i] = x[i] + x[i + half];
      for (int64_t i = n - half; i < half; ++i) x[i] = x[i] + 0.0f;
      n = half;
    } else {
      for (int64_t i = 0; i < n; ++i) x[i] = x[i] + 0.0f;
    }
    size = half;
  }
  return x[0];
}

ffi::Error SetUpdateImpl(ffi::Buffer<ffi::PRED> in_set, ffi::Buffer<ffi::S32> num,
                         ffi::Buffer<ffi::F32> exp, ffi::Buffer<ffi::F32> pred_w,
                         ffi::Buffer<ffi::F32> error, ffi::Buffer<ffi::F32> as_size,
                         ffi::Buffer<ffi::F32> fitness, ffi::Buffer<ffi::F32> xt,
                         ffi::Buffer<ffi::F32> consts, ffi::ResultBuffer<ffi::F32> exp_out,
                         ffi::ResultBuffer<ffi::F32> pred_w_out,
                         ffi::ResultBuffer<ffi::F32> error_out,
                         ffi::ResultBuffer<ffi::F32> as_size_out,
                         ffi::ResultBuffer<ffi::F32> fitness_out, int64_t error_before) {
  const int64_t n = in_set.element_count();
  auto wd = pred_w.dimensions();
  if (wd.size() != 2 || wd[0] != n) return ffi::Error::InvalidArgument("pred_w must be [C, P]");
  const int64_t p = wd[1];
  if (xt.element_count() != p) return ffi::Error::InvalidArgument("xt must be [P]");
  if (consts.element_count() != 8) return ffi::Error::InvalidArgument("consts must be [8]");
  if (num.element_count() != n || exp.element_count() != n || error.element_count() != n ||
      as_size.element_count() != n || fitness.element_count() != n)
    return ffi::Error::InvalidArgument("every per-classifier array must be [C]");
  const float* cv = consts.typed_data();
  // consts: payoff, (1 / |x~|^2) * eta, beta, 1 / beta, alpha, nu, eps0, 1 / eps0 (float32).
  const float payoff = cv[0], scale = cv[1], beta = cv[2], inv_beta = cv[3], alpha = cv[4],
              nu = cv[5], eps0 = cv[6], inv_eps0 = cv[7];
  const bool* s = in_set.typed_data();
  const int32_t* nm = num.typed_data();
  const float* x = xt.typed_data();
  float* e_o = exp_out->typed_data();
  float* w_o = pred_w_out->typed_data();
  float* err_o = error_out->typed_data();
  float* as_o = as_size_out->typed_data();
  float* f_o = fitness_out->typed_data();
  // Without aliasing (an input still used after the call), start from copies of the inputs.
  if (e_o != exp.typed_data()) std::memcpy(e_o, exp.typed_data(), n * sizeof(float));
  if (w_o != pred_w.typed_data()) std::memcpy(w_o, pred_w.typed_data(), n * p * sizeof(float));
  if (err_o != error.typed_data()) std::memcpy(err_o, error.typed_data(), n * sizeof(float));
  if (as_o != as_size.typed_data()) std::memcpy(as_o, as_size.typed_data(), n * sizeof(float));
  if (f_o != fitness.typed_data()) std::memcpy(f_o, fitness.typed_data(), n * sizeof(float));

  thread_local std::vector<int32_t> rows;
  rows.clear();
  int64_t set_num = 0;
  for (int64_t i = 0; i < n; ++i)
    if (s[i]) {
      rows.push_back(static_cast<int32_t>(i));
      set_num += nm[i];
    }
  if (rows.empty()) return ffi::Error::Success();
  const float set_num_f = static_cast<float>(set_num);
  thread_local std::vector<float> kn, tree;
  kn.resize(rows.size());
  for (size_t r = 0; r < rows.size(); ++r) {
    const int64_t i = rows[r];
    const float e = e_o[i] + 1.0f;
    e_o[i] = e;
    float* w = w_o + i * p;
    const float p_old = Dot(w, x, p);
    const float step = (payoff - p_old) * scale;
    for (int64_t j = 0; j < p; ++j) w[j] = std::fmaf(step, x[j], w[j]);
    // The error is measured against the updated prediction, or (error_before, xcsf's order)
    // the one before the update.
    const float p_err = error_before ? p_old : Dot(w, x, p);
    const float rate = e < inv_beta ? 1.0f / std::fmax(e, 1.0f) : beta;
    const float err = std::fmaf(rate, std::fabs(payoff - p_err) - err_o[i], err_o[i]);
    err_o[i] = err;
    as_o[i] = std::fmaf(rate, set_num_f - as_o[i], as_o[i]);
    const float kappa = err < eps0 ? 1.0f : std::pow(std::fmax(err, eps0) * inv_eps0, -nu) * alpha;
    kn[r] = kappa * static_cast<float>(nm[i]);
  }
  tree.assign(n, 0.0f);
  for (size_t r = 0; r < rows.size(); ++r) tree[rows[r]] = kn[r];
  float total = TreeSum(tree, n);
  if (!(total > 0.0f)) total = 1.0f;
  const float inv_total = 1.0f / total;
  for (size_t r = 0; r < rows.size(); ++r) {
    const int64_t i = rows[r];
    f_o[i] = std::fmaf(beta, std::fmaf(kn[r], inv_total, -f_o[i]), f_o[i]);
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxlcsSetUpdate, SetUpdateImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // in_set [C]
                                  .Arg<ffi::Buffer<ffi::S32>>()   // num [C]
                                  .Arg<ffi::Buffer<ffi::F32>>()   // exp [C]
                                  .Arg<ffi::Buffer<ffi::F32>>()   // pred_w [C, P]
                                  .Arg<ffi::Buffer<ffi::F32>>()   // error [C]
                                  .Arg<ffi::Buffer<ffi::F32>>()   // as_size [C]
                                  .Arg<ffi::Buffer<ffi::F32>>()   // fitness [C]
                                  .Arg<ffi::Buffer<ffi::F32>>()   // xt [P]
                                  .Arg<ffi::Buffer<ffi::F32>>()   // consts [8]
                                  .Ret<ffi::Buffer<ffi::F32>>()   // exp
                                  .Ret<ffi::Buffer<ffi::F32>>()   // pred_w
                                  .Ret<ffi::Buffer<ffi::F32>>()   // error
                                  .Ret<ffi::Buffer<ffi::F32>>()   // as_size
                                  .Ret<ffi::Buffer<ffi::F32>>()   // fitness
                                  .Attr<int64_t>("error_before"));
