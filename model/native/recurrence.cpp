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
// In float32 on a CPU with AVX-512, or AVX2 and FMA (namespace fast, the default) the products
// are this file's own register-tiled kernels instead, computing only the rows whose sequence is still running,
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

#if defined(__AVX512F__) || (defined(__AVX2__) && defined(__FMA__))
#define NICO_TILED 1  // the float32 tiled kernels: tiles_avx512.h, else tiles_avx2.h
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


#if defined(NICO_TILED)
namespace fast {  // shared by the tiled tiers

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

}  // namespace fast
#endif

#include "tiles_avx512.h"  // the AVX-512 tier (and, inside it, the AMX tier)
#include "tiles_avx2.h"  // the AVX2 tier (where AVX-512F is not targeted)


}  // namespace

#if defined(NICO_TILED)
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
#if defined(NICO_TILED)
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
#if defined(NICO_TILED)
  const bool fast_path = on_fast_path(tiled, z0, bf16);
#else
  const bool fast_path = false;
#endif
  if (bf16 && !fast_path) Vtb = Vt.to(at::kBFloat16);
#if defined(NICO_TILED)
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
#if defined(NICO_TILED)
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
  const char* isa = "avx512";
#elif defined(NICO_TILED)
  const char* isa = "avx2";
#else
  const char* isa = "";
#endif
  m.def("tiled_isa", [isa] { return std::string(isa); },
        "the float32 tiled kernels' instruction set: avx512, avx2, or empty where none were compiled");
#if defined(NICO_TILED)
  m.def("has_tiled", [] { return true; }, "whether the float32 tiled kernels (AVX-512 or AVX2) were compiled");
  m.def("has_amx", &amx_ready, "whether --precision bf16 takes its products on AMX tiles");
#else
  m.def("has_amx", [] { return false; }, "whether --precision bf16 takes its products on AMX tiles");
  m.def("has_tiled", [] { return false; }, "whether the float32 tiled kernels (AVX-512 or AVX2) were compiled");
#endif
}
