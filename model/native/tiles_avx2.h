// The AVX2 tier of recurrence.cpp: the float32 kernels of the AVX-512 tier on 8-float vectors
// (namespace fast). Compiled where the compiler targets AVX2 and FMA but not AVX-512F (for
// example -march=native on AMD Zen 1-3 or Intel before Skylake-SP); empty elsewhere. Not a
// standalone header: recurrence.cpp includes it inside its anonymous namespace, after
// fast::Slots.
//
// Registers: AVX2 has 16 vector registers (AVX-512: 32), so a tile holds at most 16 columns
// (two vectors) by 6 rows, or 8 columns by 12 rows: 12 accumulators, the row's operand vectors
// and one broadcast. A tile's last vector is masked where the block is narrower
// (vmaskmovps); each output element is an FMA chain over the contraction in order, as on
// AVX-512, so a row's result does not depend on which other rows share its tile.

#if defined(__AVX2__) && defined(__FMA__) && !defined(__AVX512F__)
namespace fast {

template <int N>
using int_ = std::integral_constant<int, N>;

#define NICO_INLINE __attribute__((always_inline))

// the first w (0..8) lanes of a vector
struct Lanes {
  __m256i bits;
  int w;
};

inline Lanes tail_mask(int64_t width) {
  const int w = int(std::clamp<int64_t>(width, 0, 8));
  return {_mm256_cmpgt_epi32(_mm256_set1_epi32(w), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7)), w};
}

// the lanes of m at or past column col that lie below I (the input's columns)
inline Lanes input_mask(int64_t col, int64_t I, const Lanes& m) {
  return tail_mask(std::min<int64_t>(I - col, m.w));
}

inline NICO_INLINE __m256 load(const float* p, const Lanes& m) {  // lanes outside m read as 0
  return m.w == 8 ? _mm256_loadu_ps(p) : _mm256_maskload_ps(p, m.bits);
}

inline NICO_INLINE void store(float* p, const Lanes& m, __m256 v) {  // only the lanes in m
  if (m.w == 8)
    _mm256_storeu_ps(p, v);
  else
    _mm256_maskstore_ps(p, m.bits, v);
}

// One register tile: acc[r][v] (R rows, NV vectors of 8 columns, the last limited to `last`) =
// init(r, v, lanes) + sum_p a(r, p) * brow(p)[8 v .. 8 v + 7] for p < depth; then
// epi(r, v, acc, lanes).
template <int R, int NV, class A, class BRow, class Init, class Epi>
inline NICO_INLINE void tile(const A& a, const BRow& brow, int64_t depth, const Lanes& last,
                             const Init& init, const Epi& epi) {
  const Lanes full = tail_mask(8);
  __m256 acc[R][NV];
#pragma GCC unroll 16
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 2
    for (int v = 0; v < NV; ++v) acc[r][v] = init(r, v, v == NV - 1 ? last : full);
  if (last.w == 8) {
    for (int64_t p = 0; p < depth; ++p) {
      const float* bp = brow(p);
      __m256 b[NV];
#pragma GCC unroll 2
      for (int v = 0; v < NV; ++v) b[v] = _mm256_loadu_ps(bp + 8 * v);
#pragma GCC unroll 16
      for (int r = 0; r < R; ++r) {
        const __m256 ar = _mm256_set1_ps(a(r, p));
#pragma GCC unroll 2
        for (int v = 0; v < NV; ++v) acc[r][v] = _mm256_fmadd_ps(ar, b[v], acc[r][v]);
      }
    }
  } else {
    for (int64_t p = 0; p < depth; ++p) {
      const float* bp = brow(p);
      __m256 b[NV];
#pragma GCC unroll 2
      for (int v = 0; v < NV - 1; ++v) b[v] = _mm256_loadu_ps(bp + 8 * v);
      b[NV - 1] = _mm256_maskload_ps(bp + 8 * (NV - 1), last.bits);
#pragma GCC unroll 16
      for (int r = 0; r < R; ++r) {
        const __m256 ar = _mm256_set1_ps(a(r, p));
#pragma GCC unroll 2
        for (int v = 0; v < NV; ++v) acc[r][v] = _mm256_fmadd_ps(ar, b[v], acc[r][v]);
      }
    }
  }
#pragma GCC unroll 16
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 2
    for (int v = 0; v < NV; ++v) epi(r, v, acc[r][v], v == NV - 1 ? last : full);
}

// rows per tile for NV vectors: 12 accumulators, NV + 1 registers for the operands
template <int NV>
constexpr int tile_rows() { return NV == 2 ? 6 : 12; }

// run(int_<rows>, int_<NV>) for a tile of `rows` (1 .. R) rows
template <int NV, int R, class Run>
inline void sized_tile(int rows, const Run& run) {
  if constexpr (R > 0) {
    if (rows == R) return run(int_<R>{}, int_<NV>{});
    sized_tile<NV, R - 1>(rows, run);
  }
}

// Calls run(int_<R>, int_<NV>, m0, n0, last) for tiles covering an [M, N] output: columns in
// blocks of 16 (the last block 1 or 2 vectors, its last vector masked), rows in as few tiles of
// at most tile_rows as cover M, their sizes differing by at most one.
template <class Run>
void for_tiles(int64_t M, int64_t N, const Run& run) {
  for (int64_t n0 = 0; n0 < N; n0 += 16) {
    const int64_t width = std::min<int64_t>(16, N - n0);
    const int nv = int((width + 7) / 8);
    const Lanes last = tail_mask(width - 8 * (nv - 1));
    auto rows = [&](auto nvc) {
      constexpr int NV = decltype(nvc)::value, R = tile_rows<NV>();
      const int64_t tiles = (M + R - 1) / R;
      int64_t m0 = 0;
      for (int64_t i = 0; i < tiles; ++i) {
        const int size = int(M / tiles + (i < M % tiles ? 1 : 0));
        sized_tile<NV, R>(size, [&](auto rc, auto) { run(rc, nvc, m0, n0, last); });
        m0 += size;
      }
    };
    if (nv == 2)
      rows(int_<2>{});
    else
      rows(int_<1>{});
  }
}

// tanh of 8 floats: the AVX-512 tier's rational approximation (Eigen's fast float tanh: a 13/6
// odd/even polynomial pair on [-7.9053, 7.9053], x itself below 4e-4), 1 / q from vrcpps
// (2^-11.4) and two Newton steps (rounding-limited, as rcp14 and one step there)
inline NICO_INLINE __m256 tanh8(__m256 x) {
  const __m256 bound = _mm256_set1_ps(7.90531110763549805f);
  const __m256 c = _mm256_min_ps(_mm256_max_ps(x, _mm256_sub_ps(_mm256_setzero_ps(), bound)), bound);
  const __m256 x2 = _mm256_mul_ps(c, c);
  __m256 p = _mm256_fmadd_ps(x2, _mm256_set1_ps(-2.76076847742355e-16f), _mm256_set1_ps(2.00018790482477e-13f));
  p = _mm256_fmadd_ps(x2, p, _mm256_set1_ps(-8.60467152213735e-11f));
  p = _mm256_fmadd_ps(x2, p, _mm256_set1_ps(5.12229709037114e-08f));
  p = _mm256_fmadd_ps(x2, p, _mm256_set1_ps(1.48572235717979e-05f));
  p = _mm256_fmadd_ps(x2, p, _mm256_set1_ps(6.37261928875436e-04f));
  p = _mm256_fmadd_ps(x2, p, _mm256_set1_ps(4.89352455891786e-03f));
  p = _mm256_mul_ps(c, p);
  __m256 q = _mm256_fmadd_ps(x2, _mm256_set1_ps(1.19825839466702e-06f), _mm256_set1_ps(1.18534705686654e-04f));
  q = _mm256_fmadd_ps(x2, q, _mm256_set1_ps(2.26843463243900e-03f));
  q = _mm256_fmadd_ps(x2, q, _mm256_set1_ps(4.89352518554385e-03f));
  const __m256 two = _mm256_set1_ps(2.0f);
  __m256 inv = _mm256_rcp_ps(q);
  inv = _mm256_mul_ps(inv, _mm256_fnmadd_ps(q, inv, two));
  const __m256 r = _mm256_mul_ps(p, _mm256_mul_ps(inv, _mm256_fnmadd_ps(q, inv, two)));
  const __m256 absx = _mm256_andnot_ps(_mm256_set1_ps(-0.0f), x);
  const __m256 tiny = _mm256_cmp_ps(absx, _mm256_set1_ps(0.0004f), _CMP_LT_OQ);
  return _mm256_blendv_ps(r, x, tiny);
}

// out = tanh(in), n floats
inline void tanh_n(float* out, const float* in, int64_t n) {
  int64_t i = 0;
  for (; i + 8 <= n; i += 8) _mm256_storeu_ps(out + i, tanh8(_mm256_loadu_ps(in + i)));
  if (i < n) {
    const Lanes m = tail_mask(n - i);
    store(out + i, m, tanh8(load(in + i, m)));
  }
}

// epi(i, column, acc, lanes) of the first n rows of A [., H] times M [H, H] (row-major slabs)
template <class Epi>
void rows_times(const float* A, const float* Mx, int64_t H, int64_t n, const Epi& epi) {
  for_tiles(n, H, [&](auto rc, auto nvc, int64_t m0, int64_t n0, const Lanes& last) {
    constexpr int R = decltype(rc)::value, NV = decltype(nvc)::value;
    const float *arow = A + m0 * H, *mcol = Mx + n0;
    tile<R, NV>([=](int r, int64_t p) NICO_INLINE { return arow[r * H + p]; },
                [=](int64_t p) NICO_INLINE { return mcol + p * H; }, H, last,
                [](int, int, const Lanes&) NICO_INLINE { return _mm256_setzero_ps(); },
                [&](int r, int v, __m256 acc, const Lanes& m) NICO_INLINE { epi(m0 + r, n0 + 8 * v, acc, m); });
  });
}

// C [H, H] += sum over the first n rows i of Y[i]^T G[i] (Y, G [., H] slabs)
void outer_add(float* C, const float* Y, const float* G, int64_t H, int64_t n) {
  if (n == 0) return;
  for_tiles(H, H, [&](auto rc, auto nvc, int64_t m0, int64_t n0, const Lanes& last) {
    constexpr int R = decltype(rc)::value, NV = decltype(nvc)::value;
    float* c = C + m0 * H + n0;
    const float *ycol = Y + m0, *gcol = G + n0;
    tile<R, NV>([=](int r, int64_t i) NICO_INLINE { return ycol[i * H + r]; },
                [=](int64_t i) NICO_INLINE { return gcol + i * H; }, n, last,
                [&](int r, int v, const Lanes& m) NICO_INLINE { return load(c + r * H + 8 * v, m); },
                [&](int r, int v, __m256 acc, const Lanes& m) NICO_INLINE { store(c + r * H + 8 * v, m, acc); });
  });
}

#include "tiles_amx.h"  // no AMX with AVX2 alone: the stub of amx::Packed

// The products of one parallel chunk of networks with M [K, H, H]
struct Products {
  const float* M;
  int64_t H;
  Products(const float* M_, int64_t H_, const amx::Packed*) : M(M_), H(H_) {}
  // epi(i, column, acc, lanes) of the first n rows of A [., H] times network k's M
  template <class Epi>
  void rows_times(const float* A, int64_t k, int64_t n, const Epi& epi) {
    fast::rows_times(A, M + k * H * H, H, n, epi);
  }
};

// Forward in slots: z_t = y_t @ V + a * z_{t-1} + cb + [cx * x_t, 0] and y_{t+1} = tanh(z_t) for
// the running slots (the states of rows that ended are left as they were: never read).
void forward_loop(const at::Tensor& xc, const at::Tensor& cxc, const at::Tensor& cbc,
                  const at::Tensor& ac, const at::Tensor& Vc, const at::Tensor& z0c, at::Tensor& Z,
                  at::Tensor& Y, const Slots& sl, const amx::Packed* packed) {
  const int64_t T = Z.size(0), K = sl.K, B = sl.B, H = Z.size(3), I = xc.size(3), KBH = K * B * H;
  const float *x = I ? xc.data_ptr<float>() : nullptr, *cx = cxc.data_ptr<float>();
  const float *cb = cbc.data_ptr<float>(), *a = ac.data_ptr<float>(), *V = Vc.data_ptr<float>();
  float *Zp = Z.data_ptr<float>(), *Yp = Y.data_ptr<float>();
  std::vector<float> z0s(KBH);
  sl.permute(z0s.data(), z0c.data_ptr<float>(), H, false);
  tanh_n(Yp, z0s.data(), KBH);
  for (int64_t t = 0; t < T; ++t) {
    float* zt = Zp + t * KBH;
    const float* yt = Yp + t * KBH;
    float* ynext = Yp + (t + 1) * KBH;
    const float* prev = t ? Zp + (t - 1) * KBH : z0s.data();
    const float* xt = I ? x + t * K * B * I : nullptr;
    at::parallel_for(0, K, 1, [&](int64_t k0, int64_t k1) {
      Products prod(V, H, packed);
      for (int64_t k = k0; k < k1; ++k) {
        const float *ak = a + k * H, *cbk = cb + k * H, *cxk = cx + k * I;
        const int64_t off = k * B * H;
        const int64_t* rows = sl.rows(k);
        prod.rows_times(yt + off, k, sl.running(k, t),
                        [&](int64_t i, int64_t col, __m256 acc, const Lanes& m) NICO_INLINE {
          const int64_t at = off + i * H + col;
          __m256 z = _mm256_add_ps(acc, load(cbk + col, m));
          z = _mm256_fmadd_ps(load(ak + col, m), load(prev + at, m), z);
          if (col < I) {
            const Lanes im = input_mask(col, I, m);
            z = _mm256_fmadd_ps(load(cxk + col, im), load(xt + (k * B + rows[i]) * I + col, im), z);
          }
          store(zt + at, m, z);
          store(ynext + at, m, tanh8(z));
        });
      }
    });
  }
}

// steps whose running rows' y and g are gathered before one weight-gradient product
constexpr int64_t kWeightChunk = 16;

// BPTT in slots: at step t only the slots whose last step is >= t carry a gradient. g and nxt
// hold slots; returns with g = the gradient at z_0 (slots). The weight gradient takes the
// running rows' y and g of kWeightChunk steps, gathered per network, in one outer_add: the same
// FMA chains in the same order as one outer_add per step, without loading and storing each
// network's [H, H] sums every step (K of them outgrow the L2 cache).
void backward_loop(const at::Tensor& go, const at::Tensor& xc, const at::Tensor& Z,
                   const at::Tensor& Y, const at::Tensor& ac, const at::Tensor& Vt,
                   const float* z0s, const Slots& sl, bool all_states, at::Tensor& g,
                   at::Tensor& nxt, at::Tensor& grad_V, at::Tensor& grad_a, at::Tensor& grad_cb,
                   at::Tensor& grad_cx, const amx::Packed* packed) {
  const int64_t T = Z.size(0), K = sl.K, B = sl.B, H = Z.size(3), I = xc.size(3), KBH = K * B * H;
  const float *gop = go.data_ptr<float>(), *Yp = Y.data_ptr<float>(), *Zp = Z.data_ptr<float>();
  const float *xp = I ? xc.data_ptr<float>() : nullptr, *ap = ac.data_ptr<float>();
  const float* Vtp = Vt.data_ptr<float>();
  float *gVp = grad_V.data_ptr<float>(), *gAp = grad_a.data_ptr<float>();
  float *gCBp = grad_cb.data_ptr<float>(), *gCXp = grad_cx.data_ptr<float>();
  // the output gradient entering slot i at step t (all states: every slot at every step, the
  // slots being the rows; else once, at the slot's last step)
  auto source = [&](int64_t k, int64_t i, int64_t t) {
    return all_states ? gop + t * KBH + (k * B + i) * H : gop + (k * B + sl.rows(k)[i]) * H;
  };
  auto seed = [&](float* target, int64_t k, int64_t t, int64_t from, int64_t to) {
    for (int64_t i = from; i < to; ++i) std::copy_n(source(k, i, t), H, target + (k * B + i) * H);
  };
  for (int64_t k = 0; k < K; ++k) seed(g.data_ptr<float>(), k, T - 1, 0, sl.running(k, T - 1));
  const int64_t held_rows = kWeightChunk * B * H;  // per network
  std::vector<float> Yc(K * held_rows), Gc(K * held_rows);
  std::vector<int64_t> held(K, 0);  // rows gathered per network
  int64_t steps_held = 0;
  for (int64_t t = T - 1; t >= 0; --t) {
    const bool flush = ++steps_held == kWeightChunk || t == 0;
    if (flush) steps_held = 0;
    const float* gp = g.data_ptr<float>();
    float* np = nxt.data_ptr<float>();
    const float* yt = Yp + t * KBH;  // tanh(z_{t-1}): what V multiplied to make z_t
    const float* zprev = t ? Zp + (t - 1) * KBH : z0s;
    const float* xt = I ? xp + t * K * B * I : nullptr;
    at::parallel_for(0, K, 1, [&](int64_t k0, int64_t k1) {
      Products prod(Vtp, H, packed);
      for (int64_t k = k0; k < k1; ++k) {
        const int64_t n = sl.running(k, t), off = k * B * H;
        const int64_t* rows = sl.rows(k);
        const float* ak = ap + k * H;
        float *gak = gAp + k * H, *gcbk = gCBp + k * H, *gcxk = gCXp + k * I;
        // leak, bias and gain gradients summed over the rows in registers (row by row, as
        // gak[h] += g * z would: the same roundings)
        for (int64_t col = 0; col < H; col += 8) {
          const Lanes m = tail_mask(H - col);
          __m256 sa = load(gak + col, m), sb = load(gcbk + col, m);
          for (int64_t i = 0; i < n; ++i) {
            const __m256 gv = load(gp + off + i * H + col, m);
            sa = _mm256_fmadd_ps(gv, load(zprev + off + i * H + col, m), sa);
            sb = _mm256_add_ps(sb, gv);
          }
          store(gak + col, m, sa);
          store(gcbk + col, m, sb);
        }
        for (int64_t col = 0; col < I; col += 8) {
          const Lanes m = tail_mask(I - col);
          __m256 sc = load(gcxk + col, m);
          for (int64_t i = 0; i < n; ++i)
            sc = _mm256_fmadd_ps(load(gp + off + i * H + col, m), load(xt + (k * B + rows[i]) * I + col, m), sc);
          store(gcxk + col, m, sc);
        }
        float *yc = Yc.data() + k * held_rows, *gc = Gc.data() + k * held_rows;
        std::copy_n(yt + off, n * H, yc + held[k] * H);
        std::copy_n(gp + off, n * H, gc + held[k] * H);
        held[k] += n;
        if (flush) {
          outer_add(gVp + k * H * H, yc, gc, H, held[k]);
          held[k] = 0;
        }
        if (t == 0) continue;
        prod.rows_times(gp + off, k, n, [&](int64_t i, int64_t col, __m256 acc, const Lanes& m) NICO_INLINE {
          const int64_t at = off + i * H + col;
          const __m256 y = load(yt + at, m);
          const __m256 d = _mm256_fnmadd_ps(y, y, _mm256_set1_ps(1.0f));  // 1 - y^2
          __m256 r = _mm256_mul_ps(acc, d);
          r = _mm256_fmadd_ps(load(ak + col, m), load(gp + at, m), r);
          if (all_states) r = _mm256_add_ps(r, load(source(k, i, t - 1) + col, m));
          store(np + at, m, r);
        });
        if (!all_states) seed(np, k, t - 1, n, sl.running(k, t - 1));
      }
    });
    if (t == 0) break;
    std::swap(g, nxt);
  }
}

}  // namespace fast
#endif
