// The AVX-512 tier of recurrence.cpp: float32 products as register-tiled kernels over the rows
// still running, the element-wise step in their epilogue (namespace fast). Compiled where the
// compiler targets AVX-512F (-march=native on such a CPU); empty elsewhere. Not a standalone
// header: recurrence.cpp includes it inside its anonymous namespace, after the ATen tier.

#if defined(__AVX512F__)
// ---- float32 on AVX-512: the products as register-tiled kernels over the rows still running ----
//
// A training batch's sequences end at different steps (``last``); a row's states after its last
// step are never read, and its gradient is exactly zero until BPTT reaches its last step. These
// kernels compute only the rows still running (about 14 % fewer rows on the default corpus),
// with each output element an FMA chain over the contraction in order (so a row's result does
// not depend on which other rows share its tile), and fuse the element-wise step into the
// product's epilogue while the accumulators are in registers.
namespace fast {

template <int N>
using int_ = std::integral_constant<int, N>;

inline __mmask16 tail_mask(int64_t width) {  // the lanes of a vector holding width (1..16) values
  return width >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << width) - 1u);
}

// One register tile: acc[r][v] (R rows, NV vectors of 16 columns, the last masked by `last`) =
// init(r, v) + sum_p a(r, p) * brow(p)[16 v .. 16 v + 15] for p < depth; then epi(r, v, acc, mask).
#define NICO_INLINE __attribute__((always_inline))

template <int R, int NV, class A, class BRow, class Init, class Epi>
inline NICO_INLINE void tile(const A& a, const BRow& brow, int64_t depth, __mmask16 last, const Init& init,
                 const Epi& epi) {
  __m512 acc[R][NV];
#pragma GCC unroll 16
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) acc[r][v] = init(r, v, v == NV - 1 ? last : __mmask16(0xFFFF));
  for (int64_t p = 0; p < depth; ++p) {
    const float* bp = brow(p);
    __m512 b[NV];
#pragma GCC unroll 8
    for (int v = 0; v < NV - 1; ++v) b[v] = _mm512_loadu_ps(bp + 16 * v);
    b[NV - 1] = _mm512_maskz_loadu_ps(last, bp + 16 * (NV - 1));
#pragma GCC unroll 16
    for (int r = 0; r < R; ++r) {
      const __m512 ar = _mm512_set1_ps(a(r, p));
#pragma GCC unroll 8
      for (int v = 0; v < NV; ++v) acc[r][v] = _mm512_fmadd_ps(ar, b[v], acc[r][v]);
    }
  }
#pragma GCC unroll 16
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 8
    for (int v = 0; v < NV; ++v) epi(r, v, acc[r][v], v == NV - 1 ? last : __mmask16(0xFFFF));
}

// rows per tile for NV vectors: 16-24 accumulators (enough independent FMA chains to hide the
// latency) and NV + 1 registers for the operands
template <int NV>
constexpr int tile_rows() { return NV == 4 ? 6 : NV == 3 ? 8 : NV == 2 ? 12 : 16; }

// run(int_<rows>, int_<NV>) for a tile of `rows` (1 .. R) rows
template <int NV, int R, class Run>
inline void sized_tile(int rows, const Run& run) {
  if constexpr (R > 0) {
    if (rows == R) return run(int_<R>{}, int_<NV>{});
    sized_tile<NV, R - 1>(rows, run);
  }
}

// Calls run(int_<R>, int_<NV>, m0, n0, last) for tiles covering an [M, N] output: columns in
// blocks of 64 (the last block 1-4 vectors, its last vector masked), rows in as few tiles of at
// most tile_rows as cover M, their sizes differing by at most one (a lone remainder row would
// be one latency-bound FMA chain per vector).
template <class Run>
void for_tiles(int64_t M, int64_t N, const Run& run) {
  for (int64_t n0 = 0; n0 < N; n0 += 64) {
    const int64_t width = std::min<int64_t>(64, N - n0);
    const int nv = int((width + 15) / 16);
    const __mmask16 last = tail_mask(width - 16 * (nv - 1));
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
    switch (nv) {
      case 4: rows(int_<4>{}); break;
      case 3: rows(int_<3>{}); break;
      case 2: rows(int_<2>{}); break;
      default: rows(int_<1>{}); break;
    }
  }
}

inline __m512 zero_init(int, int, __mmask16) { return _mm512_setzero_ps(); }

// tanh of 16 floats: the rational approximation of Eigen's fast float tanh (a 13/6 odd/even
// polynomial pair on [-7.9053, 7.9053], x itself below 4e-4); within a few ulp of tanh (a test
// compares it with torch.tanh)
inline NICO_INLINE __m512 tanh16(__m512 x) {
  const __m512 bound = _mm512_set1_ps(7.90531110763549805f);
  const __m512 c = _mm512_min_ps(_mm512_max_ps(x, _mm512_sub_ps(_mm512_setzero_ps(), bound)), bound);
  const __m512 x2 = _mm512_mul_ps(c, c);
  __m512 p = _mm512_fmadd_ps(x2, _mm512_set1_ps(-2.76076847742355e-16f), _mm512_set1_ps(2.00018790482477e-13f));
  p = _mm512_fmadd_ps(x2, p, _mm512_set1_ps(-8.60467152213735e-11f));
  p = _mm512_fmadd_ps(x2, p, _mm512_set1_ps(5.12229709037114e-08f));
  p = _mm512_fmadd_ps(x2, p, _mm512_set1_ps(1.48572235717979e-05f));
  p = _mm512_fmadd_ps(x2, p, _mm512_set1_ps(6.37261928875436e-04f));
  p = _mm512_fmadd_ps(x2, p, _mm512_set1_ps(4.89352455891786e-03f));
  p = _mm512_mul_ps(c, p);
  __m512 q = _mm512_fmadd_ps(x2, _mm512_set1_ps(1.19825839466702e-06f), _mm512_set1_ps(1.18534705686654e-04f));
  q = _mm512_fmadd_ps(x2, q, _mm512_set1_ps(2.26843463243900e-03f));
  q = _mm512_fmadd_ps(x2, q, _mm512_set1_ps(4.89352518554385e-03f));
  const __m512 inv = _mm512_rcp14_ps(q);  // 1 / q to 2^-14, one Newton step: ~1 ulp (a divide costs 4x)
  const __m512 r = _mm512_mul_ps(p, _mm512_mul_ps(inv, _mm512_fnmadd_ps(q, inv, _mm512_set1_ps(2.0f))));
  const __mmask16 tiny = _mm512_cmp_ps_mask(_mm512_abs_ps(x), _mm512_set1_ps(0.0004f), _CMP_LT_OQ);
  return _mm512_mask_blend_ps(tiny, r, x);
}

// out = tanh(in), n floats
inline void tanh_n(float* out, const float* in, int64_t n) {
  int64_t i = 0;
  for (; i + 16 <= n; i += 16) _mm512_storeu_ps(out + i, tanh16(_mm512_loadu_ps(in + i)));
  if (i < n) {
    const __mmask16 m = tail_mask(n - i);
    _mm512_mask_storeu_ps(out + i, m, tanh16(_mm512_maskz_loadu_ps(m, in + i)));
  }
}

// epi(i, column, acc, mask) of the first n rows of A [., H] times M [H, H] (row-major slabs)
template <class Epi>
void rows_times(const float* A, const float* Mx, int64_t H, int64_t n, const Epi& epi) {
  for_tiles(n, H, [&](auto rc, auto nvc, int64_t m0, int64_t n0, __mmask16 last) {
    constexpr int R = decltype(rc)::value, NV = decltype(nvc)::value;
    const float *arow = A + m0 * H, *mcol = Mx + n0;
    tile<R, NV>([=](int r, int64_t p) NICO_INLINE { return arow[r * H + p]; },
                [=](int64_t p) NICO_INLINE { return mcol + p * H; }, H, last,
                [](int r, int v, __mmask16 m) { return zero_init(r, v, m); },
                [&](int r, int v, __m512 acc, __mmask16 m) NICO_INLINE { epi(m0 + r, n0 + 16 * v, acc, m); });
  });
}

// C [H, H] += sum over the first n rows i of Y[i]^T G[i] (Y, G [., H] slabs)
void outer_add(float* C, const float* Y, const float* G, int64_t H, int64_t n) {
  if (n == 0) return;
  for_tiles(H, H, [&](auto rc, auto nvc, int64_t m0, int64_t n0, __mmask16 last) {
    constexpr int R = decltype(rc)::value, NV = decltype(nvc)::value;
    float* c = C + m0 * H + n0;
    const float *ycol = Y + m0, *gcol = G + n0;
    tile<R, NV>([=](int r, int64_t i) NICO_INLINE { return ycol[i * H + r]; },
                [=](int64_t i) NICO_INLINE { return gcol + i * H; }, n, last,
                [&](int r, int v, __mmask16 m) NICO_INLINE { return _mm512_maskz_loadu_ps(m, c + r * H + 16 * v); },
                [&](int r, int v, __m512 acc, __mmask16 m) NICO_INLINE { _mm512_mask_storeu_ps(c + r * H + 16 * v, m, acc); });
  });
}

#include "tiles_amx.h"  // the AMX tier (namespace fast::amx)


// The products of one parallel chunk of networks with M [K, H, H]: the float32 kernels, or
// with `packed` (bf16 products on AMX: M rounded and packed once per call) the tile products
struct Products {
  const float* M;
  int64_t H;
#if defined(NICO_AMX)
  const amx::Packed* packed;
  std::optional<amx::Tiles> tiles;
  std::optional<amx::Scratch> scratch;
  Products(const float* M_, int64_t H_, const amx::Packed* p) : M(M_), H(H_), packed(p) {
    if (p) {
      tiles.emplace();
      scratch.emplace(p->Hp);
    }
  }
#else
  Products(const float* M_, int64_t H_, const amx::Packed*) : M(M_), H(H_) {}
#endif
  // epi(i, column, acc, mask) of the first n rows of A [., H] times network k's M
  template <class Epi>
  void rows_times(const float* A, int64_t k, int64_t n, const Epi& epi) {
#if defined(NICO_AMX)
    if (packed) return amx::rows_times(A, packed->of(k), H, n, *scratch, epi);
#endif
    fast::rows_times(A, M + k * H * H, H, n, epi);
  }
};

inline __mmask16 input_mask(int64_t col, int64_t I, __mmask16 m) {  // lanes col.. below I
  if (col >= I) return 0;
  return m & tail_mask(I - col);
}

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
                        [&](int64_t i, int64_t col, __m512 acc, __mmask16 m) NICO_INLINE {
          const int64_t at = off + i * H + col;
          __m512 z = _mm512_add_ps(acc, _mm512_maskz_loadu_ps(m, cbk + col));
          z = _mm512_fmadd_ps(_mm512_maskz_loadu_ps(m, ak + col), _mm512_maskz_loadu_ps(m, prev + at), z);
          const __mmask16 im = input_mask(col, I, m);
          if (im)
            z = _mm512_fmadd_ps(_mm512_maskz_loadu_ps(im, cxk + col),
                                _mm512_maskz_loadu_ps(im, xt + (k * B + rows[i]) * I + col), z);
          _mm512_mask_storeu_ps(zt + at, m, z);
          _mm512_mask_storeu_ps(ynext + at, m, tanh16(z));
        });
      }
    });
  }
}

// BPTT in slots: at step t only the slots whose last step is >= t carry a gradient. g and nxt
// hold slots; returns with g = the gradient at z_0 (slots).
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
#if defined(NICO_AMX)
  std::optional<amx::WeightGrad> wg;  // bf16: the weight gradient on the tiles too
  if (packed) wg.emplace(K, H);
#endif
  for (int64_t t = T - 1; t >= 0; --t) {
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
        for (int64_t col = 0; col < H; col += 16) {
          const __mmask16 m = tail_mask(H - col);
          __m512 sa = _mm512_maskz_loadu_ps(m, gak + col), sb = _mm512_maskz_loadu_ps(m, gcbk + col);
          for (int64_t i = 0; i < n; ++i) {
            const __m512 gv = _mm512_maskz_loadu_ps(m, gp + off + i * H + col);
            sa = _mm512_fmadd_ps(gv, _mm512_maskz_loadu_ps(m, zprev + off + i * H + col), sa);
            sb = _mm512_add_ps(sb, gv);
          }
          _mm512_mask_storeu_ps(gak + col, m, sa);
          _mm512_mask_storeu_ps(gcbk + col, m, sb);
        }
        for (int64_t col = 0; col < I; col += 16) {
          const __mmask16 m = tail_mask(I - col);
          __m512 sc = _mm512_maskz_loadu_ps(m, gcxk + col);
          for (int64_t i = 0; i < n; ++i)
            sc = _mm512_fmadd_ps(_mm512_maskz_loadu_ps(m, gp + off + i * H + col),
                                 _mm512_maskz_loadu_ps(m, xt + (k * B + rows[i]) * I + col), sc);
          _mm512_mask_storeu_ps(gcxk + col, m, sc);
        }
#if defined(NICO_AMX)
        if (wg) wg->add(k, yt + off, gp + off, n); else
#endif
        outer_add(gVp + k * H * H, yt + off, gp + off, H, n);
        if (t == 0) continue;
        prod.rows_times(gp + off, k, n, [&](int64_t i, int64_t col, __m512 acc, __mmask16 m) NICO_INLINE {
          const int64_t at = off + i * H + col;
          const __m512 y = _mm512_maskz_loadu_ps(m, yt + at);
          const __m512 d = _mm512_fnmadd_ps(y, y, _mm512_set1_ps(1.0f));  // 1 - y^2
          __m512 r = _mm512_mul_ps(acc, d);
          r = _mm512_fmadd_ps(_mm512_maskz_loadu_ps(m, ak + col), _mm512_maskz_loadu_ps(m, gp + at), r);
          if (all_states) r = _mm512_add_ps(r, _mm512_maskz_loadu_ps(m, source(k, i, t - 1) + col));
          _mm512_mask_storeu_ps(np + at, m, r);
        });
        if (!all_states) seed(np, k, t - 1, n, sl.running(k, t - 1));
      }
    });
    if (t == 0) break;
    std::swap(g, nxt);
  }
#if defined(NICO_AMX)
  if (wg) wg->finish(gVp);
#endif
}

}  // namespace fast
#endif
