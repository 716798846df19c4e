// The fused CTRNN recurrence of model/fused.py as one C++ time loop (forward and BPTT).
//
//   z_{t+1} = a * z_t + cb + [cx * x_t, 0] + tanh(z_t) @ V        (K networks, batch B, H units)
//
// Per step the forward is one batched product (ATen's bmm: MKL/oneDNN) and one pass that adds
// the leak, bias and input drive, then ATen's vectorised tanh. The backward does per step one
// batched product g @ V^T and one pass that forms the next gradient (times 1 - y^2, plus the
// leak), accumulates the leak, bias and gain gradients over the batch, and copies the step's
// y and g into chunk buffers; every chunk of steps (model.fused.NATIVE_CHUNK, 16) the weight
// gradient is one product [H, chunk*B] x [chunk*B, H] per network instead of one per step with
// a contraction of only B.
//
// In float32 on a CPU with AVX-512 (namespace fast, the default) the products are this file's
// own register-tiled kernels instead, computing only the rows whose sequence is still running,
// with the element-wise step (and the forward's tanh) in their epilogue. With bfloat16
// products (--precision bf16) on a CPU with AMX-BF16 the same loops take y @ V, g @ V^T and the
// weight gradient as tile products (namespace fast::amx: bfloat16 operands, float32 sums). The
// loops above serve float64, bfloat16 products without AMX and other CPUs.
#include <torch/extension.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <cstdint>
#include <optional>
#include <type_traits>
#include <vector>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif
#if defined(__AMX_TILE__) && defined(__AMX_BF16__) && defined(__AVX512BF16__)
#define NICO_AMX 1
#include <sys/syscall.h>
#include <unistd.h>
#endif

namespace {

// bfloat16 <-> float32 on the bits (round to nearest even; the states are finite)
inline float bf16_to_float(uint16_t v) { return __builtin_bit_cast(float, uint32_t(v) << 16); }
inline uint16_t float_to_bf16(float f) {
  uint32_t u = __builtin_bit_cast(uint32_t, f);
  return uint16_t((u + 0x7FFFu + ((u >> 16) & 1u)) >> 16);
}

void to_bf16(uint16_t* out, const float* in, int64_t n) {
#pragma omp simd
  for (int64_t i = 0; i < n; ++i) out[i] = float_to_bf16(in[i]);
}

inline uint16_t* bf16_ptr(at::Tensor& t) { return reinterpret_cast<uint16_t*>(t.data_ptr<at::BFloat16>()); }

// z_t = [prod] + a * z_{t-1} + cb + [cx * x_t, 0], where prod (bf16) is y_t @ V, or (prod
// null) z_t already holds y_t @ V
template <typename scalar_t>
void drive_step(scalar_t* zt, const scalar_t* prev, const scalar_t* a, const scalar_t* cb,
                const scalar_t* cx, const scalar_t* xt, int64_t K, int64_t B, int64_t H, int64_t I,
                const uint16_t* prod) {
  at::parallel_for(0, K, 1, [&](int64_t k0, int64_t k1) {
    for (int64_t k = k0; k < k1; ++k) {
      const scalar_t* ak = a + k * H;
      const scalar_t* cbk = cb + k * H;
      const scalar_t* cxk = cx + k * I;
      for (int64_t b = 0; b < B; ++b) {
        const int64_t row = (k * B + b) * H;
        scalar_t* z = zt + row;
        const scalar_t* p = prev + row;
        const scalar_t* x = xt + (k * B + b) * I;
        if (prod) {
          const uint16_t* q = prod + row;
#pragma omp simd
          for (int64_t h = 0; h < H; ++h) z[h] = bf16_to_float(q[h]);
        }
#pragma omp simd
        for (int64_t h = 0; h < I; ++h) z[h] += cbk[h] + ak[h] * p[h] + cxk[h] * x[h];
#pragma omp simd
        for (int64_t h = I; h < H; ++h) z[h] += cbk[h] + ak[h] * p[h];
      }
    }
  });
}

template <typename s_t>
void backward_loop(const at::Tensor& go, const at::Tensor& xc, const at::Tensor& Z,
                   const at::Tensor& Y, const at::Tensor& ac, const at::Tensor& Vt,
                   const at::Tensor& z0c, const at::Tensor& last_c, bool all_states, at::Tensor& g,
                   at::Tensor& nxt, at::Tensor& grad_V, at::Tensor& grad_a, at::Tensor& grad_cb,
                   at::Tensor& grad_cx, int64_t chunk, const at::Tensor& Vtb) {
  const int64_t T = Z.size(0), K = Z.size(1), B = Z.size(2), H = Z.size(3), I = xc.size(3);
  // with bf16 products (Vtb defined), g @ V^T is taken in bfloat16 (AMX where the CPU has it)
  const bool bf16 = Vtb.defined();
  // y and g of the chunk's steps, [K, chunk * B, H], in float32 or (bf16) bfloat16
  auto chunk_opts = bf16 ? g.options().dtype(at::kBFloat16) : g.options();
  auto Yc = at::empty({K, chunk * B, H}, chunk_opts), Gc = at::empty({K, chunk * B, H}, chunk_opts);
  at::Tensor gb, pb;  // bf16(g) and bf16(g @ V^T)
  uint16_t *gbp = nullptr, *pbp = nullptr, *Ycbp = nullptr, *Gcbp = nullptr;
  if (bf16) {
    gb = at::empty(g.sizes(), chunk_opts);
    pb = at::empty_like(gb);
    gbp = bf16_ptr(gb), pbp = bf16_ptr(pb), Ycbp = bf16_ptr(Yc), Gcbp = bf16_ptr(Gc);
  }
  const int64_t* lastp = all_states ? nullptr : last_c.data_ptr<int64_t>();
  const s_t* gop = go.data_ptr<s_t>();
  const s_t* Yp = Y.data_ptr<s_t>();
  const s_t* Zp = Z.data_ptr<s_t>();
  const s_t* z0p = z0c.data_ptr<s_t>();
  const s_t* xp = I ? xc.data_ptr<s_t>() : nullptr;
  const s_t* ap = ac.data_ptr<s_t>();
  s_t* gAp = grad_a.data_ptr<s_t>();
  s_t* gCBp = grad_cb.data_ptr<s_t>();
  s_t* gCXp = grad_cx.data_ptr<s_t>();
  s_t* Ycp = bf16 ? nullptr : Yc.data_ptr<s_t>();
  s_t* Gcp = bf16 ? nullptr : Gc.data_ptr<s_t>();
  const int64_t KBH = K * B * H;
  // the gradient entering state t: all states', or the rows whose last step is t
  auto inject = [&](s_t* target, int64_t t) {
    if (all_states) {
      const s_t* src = gop + t * KBH;
      for (int64_t i = 0; i < KBH; ++i) target[i] += src[i];
      return;
    }
    for (int64_t kb = 0; kb < K * B; ++kb) {
      if (lastp[kb] != t) continue;
      const s_t* src = gop + kb * H;
      s_t* dst = target + kb * H;
      for (int64_t h = 0; h < H; ++h) dst[h] += src[h];
    }
  };
  inject(g.data_ptr<s_t>(), T - 1);
  if constexpr (std::is_same_v<s_t, float>) {
    if (bf16) to_bf16(gbp, g.data_ptr<float>(), KBH);
  }
  int64_t filled = 0;  // steps held in the chunk buffers (slot = position from the chunk's end)
  for (int64_t t = T - 1; t >= 0; --t) {
    const s_t* gp = g.data_ptr<s_t>();
    const s_t* yt = Yp + t * KBH;  // tanh(z_{t-1}): what V multiplied to make z_t
    const s_t* zprev = t ? Zp + (t - 1) * KBH : z0p;
    const s_t* xt = I ? xp + t * K * B * I : nullptr;
    const int64_t slot = filled;
    if (chunk == 1) grad_V.baddbmm_(Y[t].transpose(1, 2), g);
    if (t && bf16) {
      at::bmm_out(pb, gb, Vtb);
    } else if (t) {
      at::bmm_out(nxt, g, Vt);
    }
    s_t* np = nxt.data_ptr<s_t>();
    at::parallel_for(0, K, 1, [&](int64_t k0, int64_t k1) {
      for (int64_t k = k0; k < k1; ++k) {
        const s_t* ak = ap + k * H;
        s_t* gak = gAp + k * H;
        s_t* gcbk = gCBp + k * H;
        s_t* gcxk = gCXp + k * I;
        for (int64_t b = 0; b < B; ++b) {
          const int64_t row = (k * B + b) * H;
          const s_t* gr = gp + row;
          const s_t* yr = yt + row;
          const s_t* zr = zprev + row;
#pragma omp simd
          for (int64_t h = 0; h < H; ++h) {
            gak[h] += gr[h] * zr[h];
            gcbk[h] += gr[h];
          }
          if (I) {
            const s_t* xr = xt + (k * B + b) * I;
#pragma omp simd
            for (int64_t h = 0; h < I; ++h) gcxk[h] += gr[h] * xr[h];
          }
          const int64_t crow = ((k * chunk + slot) * B + b) * H;
          if constexpr (std::is_same_v<s_t, float>) {
            if (bf16 && chunk > 1) {
              to_bf16(Gcbp + crow, gr, H);
              to_bf16(Ycbp + crow, yr, H);
            }
          }
          if (chunk > 1 && !bf16) {
            s_t* gc = Gcp + crow;
            s_t* yc = Ycp + crow;
#pragma omp simd
            for (int64_t h = 0; h < H; ++h) {
              gc[h] = gr[h];
              yc[h] = yr[h];
            }
          }
          if (t) {
            s_t* nr = np + row;
            if (bf16) {
              const uint16_t* q = pbp + row;
#pragma omp simd
              for (int64_t h = 0; h < H; ++h)
                nr[h] = bf16_to_float(q[h]) * (s_t(1) - yr[h] * yr[h]) + ak[h] * gr[h];
            } else {
#pragma omp simd
              for (int64_t h = 0; h < H; ++h)
                nr[h] = nr[h] * (s_t(1) - yr[h] * yr[h]) + ak[h] * gr[h];
            }
            // the gradient entering state t - 1 from the output
            const s_t* src = all_states ? gop + (t - 1) * KBH + row
                                        : (lastp[k * B + b] == t - 1 ? gop + (k * B + b) * H : nullptr);
            if (src) {
#pragma omp simd
              for (int64_t h = 0; h < H; ++h) nr[h] += src[h];
            }
            if constexpr (std::is_same_v<s_t, float>) {
              if (bf16) to_bf16(gbp + row, nr, H);
            }
          }
        }
      }
    });
    ++filled;
    if (filled == chunk || t == 0) {
      if (chunk > 1 && bf16)
        grad_V.add_(at::bmm(Yc.narrow(1, 0, filled * B).transpose(1, 2), Gc.narrow(1, 0, filled * B)));
      else if (chunk > 1)
        grad_V.baddbmm_(Yc.narrow(1, 0, filled * B).transpose(1, 2), Gc.narrow(1, 0, filled * B));
      filled = 0;
    }
    if (t == 0) break;
    std::swap(g, nxt);
  }
}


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

#if defined(NICO_AMX)
// ---- bf16 products on AMX: y @ V and g @ V^T as bfloat16 tile products, fp32 sums ----
//
// --precision bf16 on a CPU with AMX-BF16: each step's rows (running slots) are rounded to
// bfloat16 (nearest even) and multiplied with V (or V^T) rounded once per call, summed in
// float32 by the tiles (TDPBF16PS) and handed to the same epilogue as the float32 kernels; the
// weight gradient is a tile product too (WeightGrad). Tiles 0-3 hold C (2 x 2 blocks of 16 rows
// x 16 columns), 4-5 the rows (16 x 32 bf16), 6-7 V (16 pairs x 16 columns).
namespace amx {

inline bool usable() {  // Linux hands out the tile state on request (once per process)
  static const bool ok = syscall(SYS_arch_prctl, 0x1023 /* ARCH_REQ_XCOMP_PERM */, 18 /* XTILEDATA */) == 0;
  return ok;
}

inline int64_t round32(int64_t n) { return (n + 31) / 32 * 32; }

// M [K, H, H] (row-major per network) in bfloat16, pairs of rows interleaved (the tiles' B
// layout): data[k][p / 2][j][p % 2] = M[k][p][j], zero-padded to Hp = round32(H) both ways
struct Packed {
  int64_t H, Hp;
  std::vector<uint16_t> data;
  Packed(const float* M, int64_t K, int64_t H_) : H(H_), Hp(round32(H_)), data(K * Hp * Hp, 0) {
    for (int64_t k = 0; k < K; ++k)
      for (int64_t p = 0; p < H; ++p)
        for (int64_t j = 0; j < H; ++j)
          data[k * Hp * Hp + (p / 2) * Hp * 2 + j * 2 + (p % 2)] = float_to_bf16(M[(k * H + p) * H + j]);
  }
  const uint16_t* of(int64_t k) const { return data.data() + k * Hp * Hp; }
};

struct alignas(64) TileConfig {
  uint8_t palette = 1, start_row = 0, reserved[14] = {};
  uint16_t colsb[16] = {};
  uint8_t rows[16] = {};
};

// the tile configuration of this thread while alive (one per parallel chunk)
struct Tiles {
  Tiles() {
    TileConfig cfg;
    for (int i = 0; i < 8; ++i) {
      cfg.rows[i] = 16;
      cfg.colsb[i] = 64;
    }
    _tile_loadconfig(&cfg);
  }
  ~Tiles() { _tile_release(); }
};

// Scratch of one thread: 32 rows in bfloat16 [32, Hp] (the padding columns stay zero) and
// their products [32, Hp] in float32
struct Scratch {
  std::vector<uint16_t> rows;
  std::vector<float> out;
  int64_t Hp;
  explicit Scratch(int64_t Hp_) : rows(32 * Hp_, 0), out(32 * Hp_), Hp(Hp_) {}
};

// epi(i, column, acc, mask) of the first n rows of A [., H] (float32) times the packed M of
// one network, as the float32 rows_times; rows beyond n in a block of 32 are stale and unused
template <class Epi>
void rows_times(const float* A, const uint16_t* Mv, int64_t H, int64_t n, Scratch& s, const Epi& epi) {
  const int64_t Hp = s.Hp;
  for (int64_t m0 = 0; m0 < n; m0 += 32) {
    const int64_t rows = std::min<int64_t>(32, n - m0);
    for (int64_t i = 0; i < rows; ++i) to_bf16(s.rows.data() + i * Hp, A + (m0 + i) * H, H);
    const bool two = rows > 16;
    for (int64_t n0 = 0; n0 < Hp; n0 += 32) {
      _tile_zero(0);
      _tile_zero(1);
      if (two) {
        _tile_zero(2);
        _tile_zero(3);
      }
      for (int64_t k0 = 0; k0 < Hp; k0 += 32) {
        _tile_loadd(4, s.rows.data() + k0, Hp * 2);
        _tile_loadd(6, Mv + (k0 / 2) * Hp * 2 + n0 * 2, Hp * 4);
        _tile_loadd(7, Mv + (k0 / 2) * Hp * 2 + (n0 + 16) * 2, Hp * 4);
        _tile_dpbf16ps(0, 4, 6);
        _tile_dpbf16ps(1, 4, 7);
        if (two) {
          _tile_loadd(5, s.rows.data() + 16 * Hp + k0, Hp * 2);
          _tile_dpbf16ps(2, 5, 6);
          _tile_dpbf16ps(3, 5, 7);
        }
      }
      _tile_stored(0, s.out.data() + n0, Hp * 4);
      _tile_stored(1, s.out.data() + n0 + 16, Hp * 4);
      if (two) {
        _tile_stored(2, s.out.data() + 16 * Hp + n0, Hp * 4);
        _tile_stored(3, s.out.data() + 16 * Hp + n0 + 16, Hp * 4);
      }
    }
    for (int64_t i = 0; i < rows; ++i)
      for (int64_t col = 0; col < H; col += 16) {
        const __mmask16 m = tail_mask(H - col);
        epi(m0 + i, col, _mm512_maskz_loadu_ps(m, s.out.data() + i * Hp + col), m);
      }
  }
}

// r[c] = column c of the 16 x 16 block whose rows are r[0..15]
inline NICO_INLINE void transpose16(__m512 r[16]) {
  __m512 t[16], u[16];
  for (int i = 0; i < 8; ++i) {  // pairs of rows interleaved within 128-bit lanes
    t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
    t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
  }
  for (int i = 0; i < 4; ++i) {  // u[4 i + c]: columns c, c + 4, c + 8, c + 12 of rows 4 i .. 4 i + 3
    u[4 * i] = _mm512_shuffle_ps(t[4 * i], t[4 * i + 2], 0x44);
    u[4 * i + 1] = _mm512_shuffle_ps(t[4 * i], t[4 * i + 2], 0xEE);
    u[4 * i + 2] = _mm512_shuffle_ps(t[4 * i + 1], t[4 * i + 3], 0x44);
    u[4 * i + 3] = _mm512_shuffle_ps(t[4 * i + 1], t[4 * i + 3], 0xEE);
  }
  for (int c = 0; c < 4; ++c) {  // then the 128-bit lanes: rows 0-7 and 8-15, then all
    const __m512 v0 = _mm512_shuffle_f32x4(u[c], u[4 + c], 0x88), v1 = _mm512_shuffle_f32x4(u[c], u[4 + c], 0xDD);
    const __m512 v2 = _mm512_shuffle_f32x4(u[8 + c], u[12 + c], 0x88), v3 = _mm512_shuffle_f32x4(u[8 + c], u[12 + c], 0xDD);
    r[c] = _mm512_shuffle_f32x4(v0, v2, 0x88);
    r[c + 8] = _mm512_shuffle_f32x4(v0, v2, 0xDD);
    r[c + 4] = _mm512_shuffle_f32x4(v1, v3, 0x88);
    r[c + 12] = _mm512_shuffle_f32x4(v1, v3, 0xDD);
  }
}

// The weight gradient sum_t y_t^T g_t of every network as tile products: each step's running
// rows are appended to a chunk (y transposed, g in row pairs, both rounded to bfloat16) whose
// contraction over (step, row) runs on the tiles into a float32 sum once the chunk is full.
class WeightGrad {
 public:
  WeightGrad(int64_t K, int64_t H) : K_(K), H_(H), Hp_(round32(H)), yt_(K * Hp_ * kStride), gv_(K * kCap / 2 * Hp_ * 2),
                                     acc_(K * Hp_ * Hp_, 0.0f), filled_(K, 0) {}

  // network k's step: rows 0..n-1 of y and g [., H] (tiles configured by the caller)
  void add(int64_t k, const float* y, const float* g, int64_t n) {
    const int64_t H = H_, Hp = Hp_;  // locals: the vector stores below may alias the members
    const int64_t pairs = (n + 1) / 2;
    if (filled_[k] + 2 * pairs > kCap) flush(k);
    const int64_t c0 = filled_[k];
    uint16_t* yt = yt_.data() + k * Hp * kStride;
    // y^T: rows 16 at a time (rows beyond n zero), transposed in registers 16 columns at a time
    for (int64_t i0 = 0; i0 < 2 * pairs; i0 += 16)
      for (int64_t p0 = 0; p0 < H; p0 += 16) {
        const __mmask16 m = tail_mask(H - p0);
        __m512 r[16];
        for (int l = 0; l < 16; ++l)
          r[l] = _mm512_maskz_loadu_ps(i0 + l < n ? m : __mmask16(0), y + (i0 + l) * H + p0);
        transpose16(r);
        for (int64_t c = 0; c < std::min<int64_t>(16, H - p0); ++c)
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(yt + (p0 + c) * kStride + c0 + i0),
                              (__m256i)_mm512_cvtneps_pbh(r[c]));
      }
    // g in row pairs: gv[c / 2][j][c % 2]
    uint16_t* gv = gv_.data() + k * kCap / 2 * Hp * 2 + (c0 / 2) * Hp * 2;
    const __m512i interleave = _mm512_set_epi16(47, 15, 46, 14, 45, 13, 44, 12, 43, 11, 42, 10, 41, 9, 40, 8, 39, 7,
                                                38, 6, 37, 5, 36, 4, 35, 3, 34, 2, 33, 1, 32, 0);  // a0 b0 a1 b1 ...
    for (int64_t q = 0; q < pairs; ++q) {
      const float* g0 = g + 2 * q * H;
      const bool second = 2 * q + 1 < n;
      for (int64_t j = 0; j < H; j += 16) {
        const __mmask16 m = tail_mask(H - j);
        const __m512i a = _mm512_castsi256_si512((__m256i)_mm512_cvtneps_pbh(_mm512_maskz_loadu_ps(m, g0 + j)));
        const __m512i b = _mm512_castsi256_si512(
            (__m256i)_mm512_cvtneps_pbh(_mm512_maskz_loadu_ps(second ? m : __mmask16(0), g0 + H + j)));
        _mm512_storeu_si512(gv + q * Hp * 2 + j * 2, _mm512_permutex2var_epi16(a, interleave, b));
      }
    }
    filled_[k] = c0 + 2 * pairs;
  }

  // network k's chunk into its float32 sum (tiles configured by the caller)
  void flush(int64_t k) {
    const int64_t Hp = Hp_;
    const int64_t c = filled_[k], cp = round32(c);
    if (c == 0) return;
    uint16_t* yt = yt_.data() + k * Hp * kStride;
    uint16_t* gv = gv_.data() + k * kCap / 2 * Hp * 2;
    for (int64_t p = 0; p < Hp; ++p) std::fill(yt + p * kStride + c, yt + p * kStride + cp, uint16_t(0));
    std::fill(gv + (c / 2) * Hp * 2, gv + (cp / 2) * Hp * 2, uint16_t(0));
    float* acc = acc_.data() + k * Hp * Hp;
    for (int64_t m0 = 0; m0 < Hp; m0 += 32)
      for (int64_t n0 = 0; n0 < Hp; n0 += 32) {
        float* a0 = acc + m0 * Hp + n0;
        _tile_loadd(0, a0, Hp * 4);
        _tile_loadd(1, a0 + 16, Hp * 4);
        _tile_loadd(2, a0 + 16 * Hp, Hp * 4);
        _tile_loadd(3, a0 + 16 * Hp + 16, Hp * 4);
        for (int64_t c0 = 0; c0 < cp; c0 += 32) {
          _tile_loadd(4, yt + m0 * kStride + c0, kStride * 2);
          _tile_loadd(5, yt + (m0 + 16) * kStride + c0, kStride * 2);
          _tile_loadd(6, gv + (c0 / 2) * Hp * 2 + n0 * 2, Hp * 4);
          _tile_loadd(7, gv + (c0 / 2) * Hp * 2 + (n0 + 16) * 2, Hp * 4);
          _tile_dpbf16ps(0, 4, 6);
          _tile_dpbf16ps(1, 4, 7);
          _tile_dpbf16ps(2, 5, 6);
          _tile_dpbf16ps(3, 5, 7);
        }
        _tile_stored(0, a0, Hp * 4);
        _tile_stored(1, a0 + 16, Hp * 4);
        _tile_stored(2, a0 + 16 * Hp, Hp * 4);
        _tile_stored(3, a0 + 16 * Hp + 16, Hp * 4);
      }
    filled_[k] = 0;
  }

  // every chunk flushed and the sums added to grad_V [K, H, H]
  void finish(float* grad_V) {
    Tiles tiles;
    for (int64_t k = 0; k < K_; ++k) {
      flush(k);
      const float* acc = acc_.data() + k * Hp_ * Hp_;
      for (int64_t p = 0; p < H_; ++p)
        for (int64_t j = 0; j < H_; ++j) grad_V[(k * H_ + p) * H_ + j] += acc[p * Hp_ + j];
    }
  }

 private:
  static constexpr int64_t kCap = 256;           // (step, row) pairs per chunk, a multiple of 32
  static constexpr int64_t kStride = kCap + 16;  // yt's row stride (16 of slack: a step writes whole blocks of 16 rows)
  int64_t K_, H_, Hp_;
  std::vector<uint16_t> yt_, gv_;
  std::vector<float> acc_;
  std::vector<int64_t> filled_;
};

}  // namespace amx
#else
namespace amx {
struct Packed {  // no tiles in this build: bf16 never takes the tiled path, so never made
  Packed(const float*, int64_t, int64_t) {}
};
}  // namespace amx
#endif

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

// The rows of every network in slots ordered by their last step, latest first: the states are
// kept slot by slot ([T, K, B, H] with slot i of network k holding row rows(k)[i]), so that the
// rows still running at step t are the first running(k, t) slots, one contiguous block.
struct Slots {
  std::vector<int64_t> order;  // [K, B]: the row in each slot
  std::vector<int64_t> last;   // [K, B]: each slot's last step; empty: all rows run all steps
  int64_t K, B;
  Slots(const at::Tensor& last_c, bool all_states, int64_t K_, int64_t B_) : K(K_), B(B_) {
    order.resize(K * B);
    for (int64_t k = 0; k < K; ++k)
      for (int64_t b = 0; b < B; ++b) order[k * B + b] = b;
    if (all_states) return;
    const int64_t* lp = last_c.data_ptr<int64_t>();
    last.resize(K * B);
    for (int64_t k = 0; k < K; ++k) {
      int64_t* o = order.data() + k * B;
      std::stable_sort(o, o + B, [&](int64_t i, int64_t j) { return lp[k * B + i] > lp[k * B + j]; });
      for (int64_t i = 0; i < B; ++i) last[k * B + i] = lp[k * B + o[i]];
    }
  }
  const int64_t* rows(int64_t k) const { return order.data() + k * B; }
  int64_t running(int64_t k, int64_t t) const {  // slots whose last step is >= t
    if (last.empty()) return B;
    const int64_t* l = last.data() + k * B;
    int64_t n = 0;
    while (n < B && l[n] >= t) ++n;
    return n;
  }
  // [K, B] int64: the slot of each row
  at::Tensor slot_of_rows() const {
    auto out = at::empty({K, B}, at::kLong);
    int64_t* p = out.data_ptr<int64_t>();
    for (int64_t k = 0; k < K; ++k)
      for (int64_t i = 0; i < B; ++i) p[k * B + order[k * B + i]] = i;
    return out;
  }
  // dst slot i of network k = src row rows(k)[i] (to_rows: the other way), [K, B, H] slabs
  void permute(float* dst, const float* src, int64_t H, bool to_rows) const {
    for (int64_t k = 0; k < K; ++k)
      for (int64_t i = 0; i < B; ++i) {
        const int64_t s = (k * B + i) * H, r = (k * B + order[k * B + i]) * H;
        std::copy_n(src + (to_rows ? s : r), H, dst + (to_rows ? r : s));
      }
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

}  // namespace

#if defined(__AVX512F__)
// whether --precision bf16 runs on the tiled path (tile products where the CPU has AMX-BF16
// and Linux lends the tile state); else it keeps the ATen loops
bool amx_ready() {
#if defined(NICO_AMX)
  return fast::amx::usable();
#else
  return false;
#endif
}

// whether a call runs in namespace fast: float32 states, tiled, and bf16 only on the tiles
bool on_fast_path(bool tiled, const at::Tensor& z0, bool bf16) {
  return tiled && z0.scalar_type() == at::kFloat && (!bf16 || amx_ready());
}
#endif

// Fills Z [T, K, B, H] and Y [T + 1, K, B, H] (contiguous, given by the caller so that their
// memory can be reused): Y[0] = tanh(z0), Y[t + 1] = tanh(Z[t]).
at::Tensor forward(const at::Tensor& x, const at::Tensor& cx, const at::Tensor& cb,
                   const at::Tensor& a, const at::Tensor& V, const at::Tensor& z0,
                   const at::Tensor& last, at::Tensor& Z, at::Tensor& Y, bool bf16, bool tiled) {
  const int64_t T = x.size(0), I = x.size(3);
  const int64_t K = z0.size(0), B = z0.size(1), H = z0.size(2);
  auto xc = x.contiguous(), cxc = cx.contiguous(), cbc = cb.contiguous(), ac = a.contiguous();
  auto Vc = V.contiguous(), z0c = z0.contiguous();
  TORCH_CHECK(Z.is_contiguous() && Y.is_contiguous() && Z.size(0) == T && Y.size(0) == T + 1,
              "Z and Y must be contiguous [T, K, B, H] and [T + 1, K, B, H]");
  TORCH_CHECK(!bf16 || z0.scalar_type() == at::kFloat, "bf16 products need float32 states");
#if defined(__AVX512F__)
  if (on_fast_path(tiled, z0, bf16)) {
    const bool all_states = last.numel() == 0;
    fast::Slots sl(all_states ? last : last.to(at::kLong).contiguous(), all_states, K, B);
    std::optional<fast::amx::Packed> packed;  // bf16: V for the tiles
    if (bf16) packed.emplace(Vc.data_ptr<float>(), K, H);
    fast::forward_loop(xc, cxc, cbc, ac, Vc, z0c, Z, Y, sl, packed ? &*packed : nullptr);
    return sl.slot_of_rows();
  }
#endif
  auto y0 = Y[0];
  at::tanh_out(y0, z0c);
  at::Tensor Vb, yb, pb;  // bf16 products: V, y_t and y_t @ V in bfloat16, states in float32
  if (bf16) {
    Vb = Vc.to(at::kBFloat16);
    yb = y0.to(at::kBFloat16);
    pb = at::empty_like(yb);
  }
  AT_DISPATCH_FLOATING_TYPES(z0.scalar_type(), "recurrence_forward", [&] {
    for (int64_t t = 0; t < T; ++t) {
      auto zt = Z[t];
      if (bf16)
        at::bmm_out(pb, yb, Vb);
      else
        at::bmm_out(zt, Y[t], Vc);
      const scalar_t* prev = t ? Z[t - 1].data_ptr<scalar_t>() : z0c.data_ptr<scalar_t>();
      drive_step<scalar_t>(zt.data_ptr<scalar_t>(), prev, ac.data_ptr<scalar_t>(),
                           cbc.data_ptr<scalar_t>(), cxc.data_ptr<scalar_t>(),
                           I ? xc[t].data_ptr<scalar_t>() : nullptr, K, B, H, I,
                           bf16 ? bf16_ptr(pb) : nullptr);
      auto next = Y[t + 1];
      at::tanh_out(next, zt);
      if constexpr (std::is_same_v<scalar_t, float>) {
        if (bf16) to_bf16(bf16_ptr(yb), next.data_ptr<float>(), K * B * H);
      }
    }
  });
  return at::arange(B, at::kLong).expand({K, B}).contiguous();  // slots are the rows
}

// Gradients (cx [K, I], cb [K, H], a [K, H], V [K, H, H], z0 [K, B, H]) of the loss whose
// gradient with respect to the states is grad_out: every state's ([T, K, B, H]) when last is
// empty, else the state at step last[k, b] only (grad_out [K, B, H]).
std::vector<at::Tensor> backward(const at::Tensor& grad_out, const at::Tensor& x,
                                 const at::Tensor& Z, const at::Tensor& Y, const at::Tensor& a,
                                 const at::Tensor& V, const at::Tensor& z0, const at::Tensor& last,
                                 int64_t chunk_steps, bool bf16, bool tiled) {
  const int64_t T = Z.size(0), K = Z.size(1), B = Z.size(2), H = Z.size(3), I = x.size(3);
  const bool all_states = last.numel() == 0;
  auto go = grad_out.contiguous(), xc = x.contiguous(), ac = a.contiguous(), z0c = z0.contiguous();
  auto Vt = V.transpose(1, 2).contiguous();
  auto last_c = all_states ? last : last.to(at::kLong).contiguous();
  auto opts = z0.options();
  auto g = at::zeros({K, B, H}, opts), nxt = at::empty({K, B, H}, opts);
  auto grad_V = at::zeros({K, H, H}, opts), grad_a = at::zeros({K, H}, opts);
  auto grad_cb = at::zeros({K, H}, opts), grad_cx = at::zeros({K, I}, opts);
  const int64_t chunk = std::max<int64_t>(1, std::min<int64_t>(chunk_steps, T));
  TORCH_CHECK(!bf16 || z0.scalar_type() == at::kFloat, "bf16 products need float32 states");
  at::Tensor Vtb;
#if defined(__AVX512F__)
  const bool fast_path = on_fast_path(tiled, z0, bf16);
#else
  const bool fast_path = false;
#endif
  if (bf16 && !fast_path) Vtb = Vt.to(at::kBFloat16);
#if defined(__AVX512F__)
  std::optional<fast::Slots> slots;  // the tiled path: g and Y[0] end in slot order
  if (fast_path) {
    nxt.zero_();
    slots.emplace(last_c, all_states, K, B);
    auto z0s = at::empty_like(z0c);
    slots->permute(z0s.data_ptr<float>(), z0c.data_ptr<float>(), H, false);
    std::optional<fast::amx::Packed> packed;  // bf16: V^T for the tiles
    if (bf16) packed.emplace(Vt.data_ptr<float>(), K, H);
    fast::backward_loop(go, xc, Z, Y, ac, Vt, z0s.data_ptr<float>(), *slots, all_states, g, nxt,
                        grad_V, grad_a, grad_cb, grad_cx, packed ? &*packed : nullptr);
  } else
#endif
  AT_DISPATCH_FLOATING_TYPES(z0.scalar_type(), "recurrence_backward", [&] {
    backward_loop<scalar_t>(go, xc, Z, Y, ac, Vt, z0c, last_c, all_states, g, nxt, grad_V, grad_a,
                            grad_cb, grad_cx, chunk, Vtb);
  });
  // z_0 enters z_1 through the leak and through tanh(z_0) @ V
  auto y0 = Y[0];
  auto grad_z0 = ac.unsqueeze(1) * g + (1 - y0 * y0) * at::bmm(g, Vt);
#if defined(__AVX512F__)
  if (slots) {  // back from slots to rows
    auto rows = at::empty_like(grad_z0);
    slots->permute(rows.data_ptr<float>(), grad_z0.data_ptr<float>(), H, true);
    grad_z0 = rows;
  }
#endif
  return {grad_cx, grad_cb, grad_a, grad_V, grad_z0};
}

// model/native/inputs.cpp
at::Tensor encoder_inputs(const std::vector<at::Tensor>& streams, const std::vector<at::Tensor>& means,
                          const std::vector<at::Tensor>& scales, int64_t width);

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("encoder_inputs", &encoder_inputs, "the encoders' standardised, time-major input block");
  m.def("forward", &forward, "fused CTRNN recurrence, forward");
  m.def("backward", &backward, "fused CTRNN recurrence, backward (BPTT)");
#if defined(__AVX512F__)
  m.def("has_tiled", [] { return true; }, "whether the float32 AVX-512 kernels were compiled");
  m.def("has_amx", &amx_ready, "whether --precision bf16 takes its products on AMX tiles");
#else
  m.def("has_amx", [] { return false; }, "whether --precision bf16 takes its products on AMX tiles");
  m.def("has_tiled", [] { return false; }, "whether the float32 AVX-512 kernels were compiled");
#endif
}
