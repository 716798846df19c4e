// The AMX tier of recurrence.cpp: bfloat16 products as AMX tile products with float32 sums
// (namespace fast::amx), for --precision bf16. Compiled where the compiler targets AMX-TILE,
// AMX-BF16 and AVX512-BF16 (NICO_AMX, defined in recurrence.cpp); otherwise only a stub of
// amx::Packed. Not a standalone header: tiles_avx512.h includes it inside namespace fast.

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
