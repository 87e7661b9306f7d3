// The LIF population kernel of jaxlcs.snn.evaluate as one XLA FFI call on CPU (jaxlcs.native).
//
// Same dynamics, same float32 operations in the same order as the XLA kernel
// (`snn._block_rollout`), so the results are equal bit for bit (tests/jaxlcs/test_native.py):
//
// - a neuron's current is a sum over its sources in source order, inputs first, hidden neurons
//   second, and the two partial sums added. Each product is a weight times a spike (0 or 1) or
//   a signed spike (0 or +-1): exact in float32, so fusing it into its add changes no sum;
// - the LIF update is ((m + current) + a) - b * m, clamped at 0, then the reset to c (eq. 2-3),
//   with the last multiply-subtract fused (one rounding), as XLA's CPU code fuses it;
// - the input-current ablation (snn_input = "current") multiplies weights by the real inputs:
//   those products round, and are fused into the sum where XLA's CPU code fuses them.
//
// Like the XLA kernel, it runs 8 classifiers at a time, one per lane of an AVX2 vector: their
// enabled weights are moved to a classifier-last scratch ([target][source][lane], 8 x 8 blocks
// transposed in registers) that stays in L1 for all sub-steps, and every multiply-add is one
// vector operation over the 8 classifiers. Unlike it, the whole evaluation is one call, with
// no per-operation launches.

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <thread>
#include <vector>

#include "xla/ffi/api/ffi.h"

#if !defined(__AVX2__) || !defined(__FMA__)
#error "the native LIF kernel needs AVX2 and FMA (jaxlcs falls back to the XLA kernel)"
#endif
#include <immintrin.h>

namespace ffi = xla::ffi;

namespace {

constexpr int kLanes = 8;
constexpr int64_t kChunk = 1024;  // classifiers per task when threads share a population
constexpr float kSpiked = -1.0f;  // packed value of a neuron that spiked this sub-step

struct Consts {
  __m256 a, b, c, mthresh, zero, one, spiked;
};

inline __m256 IsSpiked(__m256 packed, const Consts& k) {
  return _mm256_cmp_ps(packed, k.spiked, _CMP_EQ_OQ);
}

inline __m256 Unpack(__m256 packed, const Consts& k) {
  return _mm256_blendv_ps(packed, k.c, IsSpiked(packed, k));
}

// eq. 2-3 on packed membranes: the new packed values (kSpiked where the neuron spiked).
inline __m256 Lif(__m256 packed, __m256 current, const Consts& k) {
  const __m256 m = Unpack(packed, k);
  __m256 t = _mm256_add_ps(_mm256_add_ps(m, current), k.a);
  t = _mm256_fnmadd_ps(k.b, m, t);  // t - b * m, one rounding (XLA's CPU code fuses it)
  t = _mm256_max_ps(t, k.zero);
  return _mm256_blendv_ps(t, k.spiked, _mm256_cmp_ps(t, k.mthresh, _CMP_GT_OQ));
}

// 8 x 8 transpose in registers: r[i] lane j -> out[j] lane i.
inline void Transpose8(const __m256* r, __m256* out) {
  __m256 t[8], u[8];
  for (int i = 0; i < 8; i += 2) {
    t[i] = _mm256_unpacklo_ps(r[i], r[i + 1]);
    t[i + 1] = _mm256_unpackhi_ps(r[i], r[i + 1]);
  }
  for (int i = 0; i < 8; i += 4) {
    u[i] = _mm256_shuffle_ps(t[i], t[i + 2], 0x44);
    u[i + 1] = _mm256_shuffle_ps(t[i], t[i + 2], 0xEE);
    u[i + 2] = _mm256_shuffle_ps(t[i + 1], t[i + 3], 0x44);
    u[i + 3] = _mm256_shuffle_ps(t[i + 1], t[i + 3], 0xEE);
  }
  for (int i = 0; i < 4; ++i) {
    out[i] = _mm256_permute2f128_ps(u[i], u[i + 4], 0x20);
    out[i + 4] = _mm256_permute2f128_ps(u[i], u[i + 4], 0x31);
  }
}

// The enabled weights of 8 classifiers (row pointers w[l], en[l], each `n` values), moved to
// lanes: out[e] lane l = w[l][e] if en[l][e] else 0. Branch-free (a link's enabled bit is a
// coin flip, which a branch would mispredict).
inline void MoveToLanes(const float* const* w, const bool* const* en, int64_t n, __m256* out) {
  int64_t e = 0;
  for (; e + 8 <= n; e += 8) {
    __m256 r[8];
    for (int l = 0; l < kLanes; ++l) {
      int64_t bits;
      std::memcpy(&bits, en[l] + e, 8);
      const __m256 on = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_cvtsi64_si128(bits)));
      r[l] = _mm256_mul_ps(_mm256_loadu_ps(w[l] + e), on);
    }
    Transpose8(r, out + e);
  }
  for (; e < n; ++e) {
    alignas(32) float v[kLanes];
    for (int l = 0; l < kLanes; ++l) v[l] = w[l][e] * static_cast<float>(en[l][e]);
    out[e] = _mm256_load_ps(v);
  }
}

// Gather one value per lane: out lane l = p[l][i] (as float).
template <typename T>
inline __m256 Gather(const T* const* p, int64_t i) {
  alignas(32) float v[kLanes];
  for (int l = 0; l < kLanes; ++l) v[l] = static_cast<float>(p[l][i]);
  return _mm256_load_ps(v);
}

// n vectors, 32-byte aligned (std::vector<__m256> does not keep the alignment).
struct Vectors {
  explicit Vectors(int64_t n)
      : ptr(static_cast<__m256*>(std::aligned_alloc(32, std::max<int64_t>(n, 1) * 32))) {}
  ~Vectors() { std::free(ptr); }
  Vectors(const Vectors&) = delete;
  Vectors& operator=(const Vectors&) = delete;
  __m256* data() { return ptr; }
  __m256* ptr;
};

struct Shape {  // inputs, hidden, outputs (the rest follows from them), sub-steps
  int64_t n_i, n_h, n_o, window;
  bool input_current, x_per_classifier;
};

// One evaluation of classifiers c0 .. c0 + lanes - 1 (lanes <= 8; missing lanes read a zero
// classifier and write nothing). NI, NH, NO: the shape as compile-time constants for the usual
// ones (so the compiler unrolls the loops over neurons: 1.5x faster), 0 = read from `s`.
template <int NI, int NH, int NO>
void Group(const Shape& s, const Consts& k, int64_t c0, int lanes, const float* w,
           const bool* en, const bool* alive_in, const float* sign, const float* x,
           const float* mem, const bool* hs, int32_t* counts, float* mem_out, bool* spk_out,
           const float* zeros_f, const bool* zeros_b, __m256* wt, __m256* p, __m256* gain,
           __m256* alive, int64_t prefetch_rows) {
  const int64_t n_i = NI ? NI : s.n_i, n_h = NH ? NH : s.n_h, n_o = NO ? NO : s.n_o;
  const int64_t n_k = n_i + n_h, n_tk = (n_h + n_o) * n_k, n_n = n_i + n_h + n_o;
  const float* wl[kLanes];
  const bool* el[kLanes];
  const bool* al[kLanes];
  const float* sl[kLanes];
  const float* xl[kLanes];
  const float* ml[kLanes];
  const bool* hl[kLanes];
  for (int l = 0; l < kLanes; ++l) {
    const bool real = l < lanes;
    const int64_t c = c0 + l;
    wl[l] = real ? w + c * n_tk : zeros_f;
    el[l] = real ? en + c * n_tk : zeros_b;
    al[l] = real ? alive_in + c * n_h : zeros_b;
    sl[l] = real ? sign + c * n_h : zeros_f;
    xl[l] = real && s.x_per_classifier ? x + c * n_i : x;
    ml[l] = real ? mem + c * n_n : zeros_f;
    hl[l] = real ? hs + c * n_h : zeros_b;
  }
  MoveToLanes(wl, el, n_tk, wt);  // wt[t * n_k + s]: the link s -> t of each lane
  // The next group's weights and bits, requested now so that they arrive while this one runs.
  if (prefetch_rows > 0) {
    const char* wn = reinterpret_cast<const char*>(w + (c0 + kLanes) * n_tk);
    const char* en_next = reinterpret_cast<const char*>(en + (c0 + kLanes) * n_tk);
    const int64_t wbytes = prefetch_rows * n_tk * 4, ebytes = prefetch_rows * n_tk;
    for (int64_t b = 0; b < wbytes; b += 64) _mm_prefetch(wn + b, _MM_HINT_T0);
    for (int64_t b = 0; b < ebytes; b += 64) _mm_prefetch(en_next + b, _MM_HINT_T0);
  }

  __m256* p_in = p;
  __m256* p_hid = p + n_i;
  __m256* p_out = p_hid + n_h;
  for (int64_t n = 0; n < n_n; ++n) p[n] = Gather(ml, n);
  for (int64_t h = 0; h < n_h; ++h) {
    alive[h] = _mm256_cmp_ps(Gather(al, h), k.zero, _CMP_NEQ_OQ);
    gain[h] = _mm256_and_ps(alive[h], Gather(sl, h));
    // A carried hidden spike is a reset membrane; a dead neuron never spikes.
    const __m256 carried = _mm256_and_ps(alive[h], _mm256_cmp_ps(Gather(hl, h), k.zero,
                                                                 _CMP_NEQ_OQ));
    p_hid[h] = _mm256_blendv_ps(p_hid[h], k.spiked, carried);
  }
  __m256 xv[64];
  for (int64_t i = 0; i < n_i; ++i) xv[i] = Gather(xl, i);
  __m256i cnt[8];
  for (int64_t o = 0; o < n_o; ++o) cnt[o] = _mm256_setzero_si256();

  __m256 sig[256], drive[64], new_out[8];
  // The signal each hidden neuron sends: its sign where it spiked in the sub-step before.
  auto signals = [&]() {
    for (int64_t h = 0; h < n_h; ++h) sig[h] = _mm256_and_ps(IsSpiked(p_hid[h], k), gain[h]);
  };
  auto output = [&]() {
    for (int64_t o = 0; o < n_o; ++o) {
      const __m256* row = wt + (n_h + o) * n_k + n_i;
      __m256 acc = k.zero;
      for (int64_t j = 0; j < n_h; ++j) acc = _mm256_fmadd_ps(row[j], sig[j], acc);
      new_out[o] = Lif(p_out[o], acc, k);
    }
  };
  auto count = [&]() {
    for (int64_t o = 0; o < n_o; ++o) {
      // a spiked lane compares to all ones, which is -1 as an integer
      cnt[o] = _mm256_sub_epi32(cnt[o], _mm256_castps_si256(IsSpiked(new_out[o], k)));
      p_out[o] = new_out[o];
    }
  };

  for (int64_t step = 0; step < s.window; ++step) {
    signals();
    output();
    if (step > 0) count();
    // Inputs of this sub-step, then the hidden neurons (inputs now, hidden spikes of before).
    if (!s.input_current)
      for (int64_t i = 0; i < n_i; ++i) {
        p_in[i] = Lif(p_in[i], xv[i], k);
        drive[i] = _mm256_and_ps(IsSpiked(p_in[i], k), k.one);
      }
    for (int64_t h = 0; h < n_h; ++h) {
      const __m256* row = wt + h * n_k;
      __m256 acc_in = k.zero;
      if (s.input_current) {
        // XLA's CPU code sums p0 + p1 + p2 + ... (p_i = w_i * x_i) as
        // fma(w2, x2, fma(w0, x0, p1)) + ...: the first product fused into the first add, each
        // later one into its own (measured on jaxlib 0.10; tests/jaxlcs/test_native.py).
        if (n_i >= 2) acc_in = _mm256_mul_ps(row[1], xv[1]);
        for (int64_t i = 0; i < n_i; ++i)
          if (i != 1) acc_in = _mm256_fmadd_ps(row[i], xv[i], acc_in);
      } else {
        for (int64_t i = 0; i < n_i; ++i) acc_in = _mm256_fmadd_ps(row[i], drive[i], acc_in);
      }
      __m256 acc = k.zero;
      for (int64_t j = 0; j < n_h; ++j) acc = _mm256_fmadd_ps(row[n_i + j], sig[j], acc);
      const __m256 updated = Lif(p_hid[h], _mm256_add_ps(acc_in, acc), k);
      p_hid[h] = _mm256_blendv_ps(Unpack(p_hid[h], k), updated, alive[h]);
    }
  }
  signals();
  output();
  count();

  alignas(32) float v[kLanes];
  alignas(32) int32_t ci[kLanes];
  for (int64_t n = 0; n < n_n; ++n) {
    _mm256_store_ps(v, Unpack(p[n], k));
    for (int l = 0; l < lanes; ++l) mem_out[(c0 + l) * n_n + n] = v[l];
  }
  for (int64_t h = 0; h < n_h; ++h) {
    _mm256_store_ps(v, IsSpiked(p_hid[h], k));
    for (int l = 0; l < lanes; ++l) spk_out[(c0 + l) * n_h + h] = v[l] != 0.0f;
  }
  for (int64_t o = 0; o < n_o; ++o) {
    _mm256_store_si256(reinterpret_cast<__m256i*>(ci), cnt[o]);
    for (int l = 0; l < lanes; ++l) counts[(c0 + l) * n_o + o] = ci[l];
  }
}

ffi::Error LifImpl(ffi::Buffer<ffi::F32> weights, ffi::Buffer<ffi::PRED> enabled,
                   ffi::Buffer<ffi::PRED> node_alive, ffi::Buffer<ffi::F32> node_sign,
                   ffi::Buffer<ffi::F32> x, ffi::Buffer<ffi::F32> membrane,
                   ffi::Buffer<ffi::PRED> hidden_spikes, ffi::Buffer<ffi::F32> consts,
                   ffi::ResultBuffer<ffi::S32> counts_out, ffi::ResultBuffer<ffi::F32> membrane_out,
                   ffi::ResultBuffer<ffi::PRED> spikes_out, int64_t window,
                   int64_t input_current, int64_t threads, ffi::ThreadPool pool) {
  auto wd = weights.dimensions();
  if (wd.size() != 3) return ffi::Error::InvalidArgument("weights must be [C, T, K]");
  Shape s{};
  const int64_t n_cl = wd[0], n_t = wd[1], n_k = wd[2];
  auto ad = node_alive.dimensions();
  if (ad.size() != 2 || ad[0] != n_cl) return ffi::Error::InvalidArgument("node_alive: [C, H]");
  s.n_h = ad[1];
  s.n_o = n_t - s.n_h;
  s.n_i = n_k - s.n_h;
  const int64_t n_n = s.n_i + s.n_h + s.n_o;
  s.window = window;
  s.input_current = input_current != 0;
  if (s.n_o < 1 || s.n_o > 8 || s.n_i < 0 || s.n_i > 64 || s.n_h < 1 || s.n_h > 256)
    return ffi::Error::InvalidArgument("network shapes out of range (O <= 8, I <= 64, H <= 256)");
  if (membrane.dimensions().size() != 2 || membrane.dimensions()[1] != n_n)
    return ffi::Error::InvalidArgument("membrane must be [C, I+H+O]");
  auto xd = x.dimensions();
  s.x_per_classifier = xd.size() == 2;
  if (!(xd.size() == 1 && xd[0] == s.n_i) &&
      !(s.x_per_classifier && xd[0] == n_cl && xd[1] == s.n_i))
    return ffi::Error::InvalidArgument("x must be [I] or [C, I]");
  if (consts.element_count() != 4) return ffi::Error::InvalidArgument("consts: [a, b, c, mthresh]");
  const float* cv = consts.typed_data();
  const Consts k{_mm256_set1_ps(cv[0]), _mm256_set1_ps(cv[1]), _mm256_set1_ps(cv[2]),
                 _mm256_set1_ps(cv[3]), _mm256_setzero_ps(),  _mm256_set1_ps(1.0f),
                 _mm256_set1_ps(kSpiked)};

  const int64_t n_tk = n_t * n_k;
  auto zeros_f = std::make_shared<std::vector<float>>(std::max<int64_t>(n_tk, n_n) + 8, 0.0f);
  auto zeros_b = std::make_shared<std::vector<char>>(n_tk + 8, 0);
  // The shapes of the paper's experiments (2 inputs: grid, mountain car; 6: Khepera) at the
  // usual paddings, compiled for their sizes; any other runs the generic code.
  auto* group = &Group<0, 0, 0>;
  if (s.n_o == 3) {
    if (s.n_i == 2 && s.n_h == 16) group = &Group<2, 16, 3>;
    if (s.n_i == 2 && s.n_h == 8) group = &Group<2, 8, 3>;
    if (s.n_i == 6 && s.n_h == 16) group = &Group<6, 16, 3>;
    if (s.n_i == 6 && s.n_h == 8) group = &Group<6, 8, 3>;
  }
  const float* w = weights.typed_data();
  const bool* en = enabled.typed_data();
  const bool* al = node_alive.typed_data();
  const float* sg = node_sign.typed_data();
  const float* xs = x.typed_data();
  const float* mem = membrane.typed_data();
  const bool* hs = hidden_spikes.typed_data();
  int32_t* counts = counts_out->typed_data();
  float* mem_out = membrane_out->typed_data();
  bool* spk_out = spikes_out->typed_data();

  // Classifiers [lo, hi), lo a multiple of 8, with scratch of its own (32-byte aligned: weights
  // in lanes, packed membranes, gains, alive masks).
  auto run = [=](int64_t lo, int64_t hi) {
    Vectors wt(n_tk), p(n_n), gain(s.n_h), alive(s.n_h);
    const bool* zb = reinterpret_cast<const bool*>(zeros_b->data());
    for (int64_t c0 = lo; c0 < hi; c0 += kLanes) {
      const int lanes = static_cast<int>(std::min<int64_t>(kLanes, hi - c0));
      group(s, k, c0, lanes, w, en, al, sg, xs, mem, hs, counts, mem_out, spk_out,
            zeros_f->data(), zb, wt.data(), p.data(), gain.data(), alive.data(),
            std::min<int64_t>(kLanes, hi - c0 - lanes));
    }
  };
  // Several threads (of XLA's CPU pool) share the population in chunks when it is large
  // enough; each classifier's result does not depend on which thread computes it.
  const int64_t n_chunks = (n_cl + kChunk - 1) / kChunk;
  int64_t helpers = threads == 1 ? 0 : std::min<int64_t>(pool.num_threads(), n_chunks - 1);
  if (threads > 1) helpers = std::min<int64_t>(helpers, threads - 1);
  if (helpers <= 0) {
    run(0, n_cl);
    return ffi::Error::Success();
  }
  // Chunks go to whoever asks next; the caller works too, then waits only for chunks that a
  // helper has taken. A helper that starts late finds none left and touches nothing but
  // `work` (shared), so nothing waits on a queued task and nothing outlives the buffers.
  struct Work {
    std::atomic<int64_t> next{0}, active{0};
  };
  auto work = std::make_shared<Work>();
  auto take_chunks = [=](bool helper) {
    if (helper) work->active.fetch_add(1);
    for (int64_t c; (c = work->next.fetch_add(1)) < n_chunks;)
      run(c * kChunk, std::min<int64_t>(n_cl, (c + 1) * kChunk));
    if (helper) work->active.fetch_sub(1);
  };
  for (int64_t i = 0; i < helpers; ++i) pool.Schedule([=] { take_chunks(true); });
  take_chunks(false);
  while (work->active.load() > 0) std::this_thread::yield();
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxlcsLif, LifImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()   // weights [C, T, K]
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // enabled [C, T, K]
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // node_alive [C, H]
                                  .Arg<ffi::Buffer<ffi::F32>>()   // node_sign [C, H]
                                  .Arg<ffi::Buffer<ffi::F32>>()   // x [I] or [C, I]
                                  .Arg<ffi::Buffer<ffi::F32>>()   // membrane [C, I+H+O]
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // hidden_spikes [C, H]
                                  .Arg<ffi::Buffer<ffi::F32>>()   // consts [a, b, c, mthresh]
                                  .Ret<ffi::Buffer<ffi::S32>>()   // counts [C, O]
                                  .Ret<ffi::Buffer<ffi::F32>>()   // membrane [C, I+H+O]
                                  .Ret<ffi::Buffer<ffi::PRED>>()  // hidden_spikes [C, H]
                                  .Attr<int64_t>("window")
                                  .Attr<int64_t>("input_current")
                                  .Attr<int64_t>("threads")  // 0: XLA's pool, 1: the caller
                                  .Ctx<ffi::ThreadPool>());
