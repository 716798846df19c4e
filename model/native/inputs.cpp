// The encoders' input block in one pass: each modality's stream standardised, moved to time-major
// order and placed on the IO units of its network (model.grounding.GroundingModel.encoder_inputs).
//
//   X[t, e * M + m, b, :d_m] = (stream_m[e, b, t, :] - mean_m[e]) * scale_m[e],  X[..., d_m:] = 0
//
// The same two roundings per value as ATen's (x - mean) * scale, so X is bit for bit the Python
// path's; one read of the streams and one sequential write of X instead of two temporaries, a
// strided copy and a zero fill.
#include <torch/extension.h>

#include <algorithm>
#include <vector>

at::Tensor encoder_inputs(const std::vector<at::Tensor>& streams, const std::vector<at::Tensor>& means,
                          const std::vector<at::Tensor>& scales, int64_t width) {
  TORCH_CHECK(!streams.empty(), "no streams");
  const int64_t M = int64_t(streams.size());
  const int64_t E = streams[0].size(0), B = streams[0].size(1), T = streams[0].size(2);
  const bool standardise = !means.empty();
  TORCH_CHECK(!standardise || (int64_t(means.size()) == M && int64_t(scales.size()) == M),
              "one mean and one scale per stream");
  std::vector<at::Tensor> s(M), mu(M), sc(M);
  for (int64_t m = 0; m < M; ++m) {
    s[m] = streams[m].contiguous();
    TORCH_CHECK(s[m].scalar_type() == at::kFloat && s[m].dim() == 4 && s[m].size(0) == E &&
                    s[m].size(1) == B && s[m].size(2) == T && s[m].size(3) <= width,
                "streams must be float32 [E, B, T, d <= width] alike");
    if (standardise) mu[m] = means[m].contiguous(), sc[m] = scales[m].contiguous();
  }
  auto X = at::empty({T, E * M, B, width}, s[0].options());
  float* out = X.data_ptr<float>();
  for (int64_t t = 0; t < T; ++t)
    for (int64_t e = 0; e < E; ++e)
      for (int64_t m = 0; m < M; ++m) {
        const int64_t d = s[m].size(3);
        const float* src = s[m].data_ptr<float>();
        const float* mean = standardise ? mu[m].data_ptr<float>() + e * d : nullptr;
        const float* scale = standardise ? sc[m].data_ptr<float>() + e * d : nullptr;
        for (int64_t b = 0; b < B; ++b) {
          const float* x = src + ((e * B + b) * T + t) * d;
          float* dst = out + (((t * E + e) * M + m) * B + b) * width;
          if (standardise) {
            for (int64_t j = 0; j < d; ++j) {
              const float centred = x[j] - mean[j];
              dst[j] = centred * scale[j];
            }
          } else {
            std::copy_n(x, d, dst);
          }
          std::fill(dst + d, dst + width, 0.0f);
        }
      }
  return X;
}
