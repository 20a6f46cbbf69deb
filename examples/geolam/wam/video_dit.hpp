#pragma once
// The Video DiT (paper, "Transition Targets and Visual Context"): a DiT-style
// video denoiser that applies conditional flow matching to the future latents
// V_+ while keeping the anchor V_0 clean.
//
//   tokens   [V_0 ; V_{+,s}]: Nv tokens per frame (E_v grid), 1 + T frames,
//            embedded by one shared Linear, plus a 2-D sincos position per
//            token and a 1-D sincos position per frame (0 = anchor)
//   time     "The anchor uses a fixed clean-time embedding": frame 0 is
//            conditioned on s = 0, frames 1..T on the sample's s; the adaLN
//            modulation is per (sample, frame) and broadcast over that
//            frame's tokens (anchor at 0, future at s); the task embedding ℓ is added to it
//   mask     "A block-causal mask lets future tokens read the anchor but
//            prevents the anchor from reading the future": anchor tokens read
//            the anchor only; future tokens read the anchor and every future
//            frame. This is Fast-WAM's first-frame-causal variant (future
//            frames attend to each other bidirectionally), not a frame-by-frame
//            causal mask.
//   output   û_vid for the future tokens ≈ u_vid = ε_v − V_+.
//
// C^t, "the anchor's layer-wise keys and values": per layer, the anchor rows
// of that layer's keys and values after QK-norm (positions are added to the
// tokens before the first block), exactly what the layer's own attention
// reads. Because the anchor reads only itself and is conditioned on s = 0 and
// ℓ, C^t depends on V_0 and ℓ only; anchor() computes it alone (deployment:
// "one fixed-clean-time anchor pass to populate C^t").
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "wam_blocks.hpp"
#include "wam_config.hpp"

namespace geolam {

// C^t: one LayerKV per Video-DiT layer, each [B, heads, Nv, head_dim].
template <class T>
struct AnchorContext {
  std::vector<LayerKV<T>> layers;
};

template <class T>
struct VideoPrediction {
  strata::Tensor<T> u_vid;   // [B, T, Nv, Cv]
  AnchorContext<T> context;  // C^t as the joint pass computed it (in the graph)
};

namespace wam_detail {

inline void require_tasks(const strata::Tensor<int64_t>& task, int64_t batch, int64_t num_tasks, const char* who) {
  if (!task.defined() || task.ndim() != 1 || task.size(0) != batch)
    throw std::invalid_argument(std::string(who) + ": expected one task index per sample, [" + std::to_string(batch) +
                                "], got " + (task.defined() ? task.shape().str() : std::string("undefined")));
  const strata::Tensor<int64_t> t = task.contiguous();
  for (int64_t b = 0; b < batch; ++b)
    if (t.data()[b] < 0 || t.data()[b] >= num_tasks)
      throw std::invalid_argument(std::string(who) + ": task index " + std::to_string(t.data()[b]) + " of sample " +
                                  std::to_string(b) + " is outside [0, " + std::to_string(num_tasks) + ")");
}

template <class T>
void require_shape(const strata::Tensor<T>& x, const strata::Shape& want, const char* who, const char* what) {
  if (!x.defined() || x.shape() != want)
    throw std::invalid_argument(std::string(who) + ": expected " + what + " as " + want.str() + ", got " +
                                (x.defined() ? x.shape().str() : std::string("undefined")));
}

}  // namespace wam_detail

template <class T = float>
class VideoDiT : public strata::nn::Module<T> {
 public:
  using Tensor = strata::Tensor<T>;
  std::shared_ptr<strata::nn::Linear<T>> patch_embed;  // Cv -> video_width
  std::shared_ptr<strata::nn::TimestepEmbedding<T>> t_embedder;
  std::shared_ptr<strata::nn::Embedding<T>> task_embedder;
  std::shared_ptr<strata::nn::ModuleList<strata::nn::DiTBlock<T>, T>> blocks;
  std::shared_ptr<AdaLNHead<T>> final_layer;  // video_width -> Cv

  VideoDiT(const WamConfig& cfg, strata::Generator& gen) : cfg_(checked(cfg)) {
    namespace nn = strata::nn;
    const int64_t D = cfg.video_width;
    patch_embed = this->register_module("patch_embed", std::make_shared<nn::Linear<T>>(cfg.video_channels, D, gen));
    patch_embed->reset_xavier(gen);
    t_embedder = this->register_module("t_embedder", std::make_shared<nn::TimestepEmbedding<T>>(D, gen, cfg.freq_dim));
    task_embedder = this->register_module("task_embedder", std::make_shared<nn::Embedding<T>>(cfg.num_tasks, D, gen));
    strata::nn::init::normal_(task_embedder->weight, gen, 0.0, 0.02);  // as DiT's class embedding
    blocks = this->register_module("blocks", std::make_shared<nn::ModuleList<nn::DiTBlock<T>, T>>());
    const nn::DiTConfig bc = wam_block_config(D, cfg.video_heads, cfg.video_head_dim, cfg.mlp_ratio, cfg.qk_norm);
    for (int64_t i = 0; i < cfg.video_depth; ++i) blocks->push_back(std::make_shared<nn::DiTBlock<T>>(bc, gen));
    final_layer = this->register_module("final_layer", std::make_shared<AdaLNHead<T>>(D, D, cfg.video_channels, gen));
    // [1 + T, Nv, D]: token position on the E_v grid plus frame position.
    const int64_t F = 1 + cfg.future_frames, Nv = cfg.tokens_per_frame();
    Tensor spatial = nn::sincos_2d<T>(D, cfg.grid_h, cfg.grid_w).reshape({1, Nv, D});
    Tensor frame = nn::sincos_1d<T>(D, F).reshape({F, 1, D});
    pos_ = this->register_buffer("pos_embed", strata::add(spatial, frame).contiguous());
  }

  // Joint training pass.
  // v0: [B, Nv, Cv] clean anchor, v_plus_s: [B, T, Nv, Cv] noisy future V_{+,s},
  // s: [B], task: [B] -> û_vid [B, T, Nv, Cv] and C^t (differentiable)
  VideoPrediction<T> forward(const Tensor& v0, const Tensor& v_plus_s, const Tensor& s,
                             const strata::Tensor<int64_t>& task) const {
    const int64_t B = v0.defined() && v0.ndim() >= 1 ? v0.size(0) : 0;
    const int64_t Tf = cfg_.future_frames, Nv = cfg_.tokens_per_frame(), Cv = cfg_.video_channels;
    wam_detail::require_shape(v0, strata::Shape{B, Nv, Cv}, "VideoDiT", "the anchor tokens V_0");
    wam_detail::require_shape(v_plus_s, strata::Shape{B, Tf, Nv, Cv}, "VideoDiT", "the noisy future tokens V_{+,s}");
    wam_detail::require_shape(s, strata::Shape{B}, "VideoDiT", "the video flow time s");
    wam_detail::require_tasks(task, B, cfg_.num_tasks, "VideoDiT");
    // Per-frame times: the anchor's fixed clean time 0, the future's s.
    std::vector<T> times(static_cast<std::size_t>(B * (1 + Tf)), T(0));
    const Tensor sc = s.contiguous();
    for (int64_t b = 0; b < B; ++b)
      for (int64_t f = 1; f <= Tf; ++f) times[static_cast<std::size_t>(b * (1 + Tf) + f)] = sc.data()[b];
    Tensor x = strata::cat(std::vector<Tensor>{embed(v0.reshape({B, 1, Nv, Cv}), 0), embed(v_plus_s, 1)}, 1);
    Tensor c = condition(times, B, 1 + Tf, task);
    // Block-causal group mask: [anchor, future] x [anchor, future].
    strata::AttentionOptions<T> opt;
    strata::GroupMask g;
    g.query_group_sizes = g.key_group_sizes = {Nv, Tf * Nv};
    g.allowed = strata::Tensor<bool>(strata::Shape{2, 2});
    g.allowed.set({0, 0}, true);
    g.allowed.set({0, 1}, false);  // the anchor never reads the future
    g.allowed.set({1, 0}, true);
    g.allowed.set({1, 1}, true);
    opt.group = g;
    VideoPrediction<T> out;
    for (const auto& blk : *blocks) {
      auto r = blk->forward_kv(x, c, nullptr, opt);
      x = r.x;
      out.context.layers.push_back({r.own.keys.slice(2, 0, Nv), r.own.values.slice(2, 0, Nv)});
    }
    Tensor u = final_layer->forward(x.slice(1, Nv, (1 + Tf) * Nv), c.slice(1, 1, 1 + Tf));
    out.u_vid = u.reshape({B, Tf, Nv, Cv});
    return out;
  }

  // The anchor pass alone (deployment): v0: [B, Nv, Cv], task: [B] -> C^t.
  // Counts its calls (anchor_passes) so tests can check one per replan.
  AnchorContext<T> anchor(const Tensor& v0, const strata::Tensor<int64_t>& task) const {
    const int64_t B = v0.defined() && v0.ndim() >= 1 ? v0.size(0) : 0;
    const int64_t Nv = cfg_.tokens_per_frame(), Cv = cfg_.video_channels;
    wam_detail::require_shape(v0, strata::Shape{B, Nv, Cv}, "VideoDiT::anchor", "the anchor tokens V_0");
    wam_detail::require_tasks(task, B, cfg_.num_tasks, "VideoDiT::anchor");
    ++anchor_passes_;
    Tensor x = embed(v0.reshape({B, 1, Nv, Cv}), 0);
    Tensor c = condition(std::vector<T>(static_cast<std::size_t>(B), T(0)), B, 1, task);
    AnchorContext<T> ctx;
    for (const auto& blk : *blocks) {
      auto r = blk->forward_kv(x, c);
      x = r.x;
      ctx.layers.push_back(r.own);
    }
    return ctx;  // the anchor's last-layer output feeds no head: only its keys/values are used
  }

  int64_t anchor_passes() const { return anchor_passes_; }
  const WamConfig& config() const { return cfg_; }

 private:
  static const WamConfig& checked(const WamConfig& c) {
    c.validate();
    return c;
  }

  // frames: [B, F, Nv, Cv], frame positions first .. first+F−1 -> [B, F·Nv, D]
  Tensor embed(const Tensor& frames, int64_t first) const {
    const int64_t B = frames.size(0), F = frames.size(1), Nv = frames.size(2), D = cfg_.video_width;
    Tensor h = strata::add(patch_embed->forward(frames), pos_.slice(0, first, first + F));
    return h.reshape({B, F * Nv, D});
  }

  // times: B·F flow times in [0, 1], frame-major per sample -> c [B, F, D] = t_emb(s_f) + ℓ
  Tensor condition(const std::vector<T>& times, int64_t B, int64_t F, const strata::Tensor<int64_t>& task) const {
    std::vector<T> scaled(times.size());
    for (std::size_t i = 0; i < times.size(); ++i) scaled[i] = static_cast<T>(kTimeEmbeddingScale * times[i]);
    Tensor t = t_embedder->forward(strata::from_vector<T>(scaled, strata::Shape{B * F})).reshape({B, F, cfg_.video_width});
    return strata::add(t, task_embedder->forward(task).reshape({B, 1, cfg_.video_width}));
  }

  WamConfig cfg_;
  Tensor pos_;  // [1 + T, Nv, D]
  mutable int64_t anchor_passes_ = 0;  // a diagnostic counter, not thread-safe
};

}  // namespace geolam
