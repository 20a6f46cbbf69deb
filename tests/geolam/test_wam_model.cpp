// The world-action model's networks: configuration, the attention masks of
// both DiTs, C^t and its cache, cached inference, gradient routing per loss
// and the masked loss. Every invariance is checked on a model whose adaLN
// gates and heads are randomized (a fresh adaLN-Zero model is an identity
// with zero heads, which would pass them vacuously), next to a positive
// control showing that the same comparison does detect a change.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <string>

#include "geolam/wam/wam_loss.hpp"
#include "geolam/wam/world_action_model.hpp"
#include "geolam_test_helpers.hpp"

namespace {

using geolam::test::max_abs_diff;

using strata::Tensor;
using Model = geolam::WorldActionModel<float>;

constexpr float kSame = 1e-6f;    // invariances: equal up to float rounding
constexpr float kChanged = 1e-4f; // a real dependency moves outputs far more than this

double grad_norm(const Tensor<float>& p) {
  const Tensor<float> g = p.grad();
  if (!g.defined()) return 0.0;
  const Tensor<float> c = g.contiguous();
  double s = 0;
  for (int64_t i = 0; i < c.numel(); ++i) s += static_cast<double>(c.data()[i]) * c.data()[i];
  return std::sqrt(s);
}

// Sum of gradient norms over the parameters whose name starts with `prefix`.
double grad_norm_under(const Model& m, const std::string& prefix) {
  double s = 0;
  int64_t found = 0;
  for (const auto& [name, p] : m.named_parameters())
    if (name.rfind(prefix, 0) == 0) {
      s += grad_norm(p);
      ++found;
    }
  EXPECT_GT(found, 0) << "no parameter under '" << prefix << "'";
  return s;
}

geolam::WamConfig tiny(bool latent = true) {
  geolam::WamConfig c = geolam::wam_preset("tiny");
  c.latent = latent;
  return c;
}

// A model with randomized adaLN gates and heads, and inputs for a batch of B.
struct Fixture {
  geolam::WamConfig cfg;
  strata::Generator gen;
  Model model;
  geolam::WamInputs<float> in;

  explicit Fixture(bool latent = true, int64_t B = 2, uint64_t seed = 11)
      : cfg(tiny(latent)), gen(seed), model(cfg, gen) {
    geolam::randomize_zero_init(model, gen, 0.2);
    const int64_t Nv = cfg.tokens_per_frame(), Cv = cfg.video_channels;
    in.v0 = strata::randn<float>({B, Nv, Cv}, gen);
    in.v_plus_s = strata::randn<float>({B, cfg.future_frames, Nv, Cv}, gen);
    in.s = strata::rand<float>({B}, gen);
    if (latent) in.x_lat = strata::randn<float>({B, cfg.latent_tokens, cfg.latent_dim}, gen);
    in.x_act = strata::randn<float>({B, cfg.horizon, cfg.action_dim}, gen);
    in.tau = strata::rand<float>({B}, gen);
    std::vector<int64_t> tasks(static_cast<std::size_t>(B));
    for (int64_t b = 0; b < B; ++b) tasks[static_cast<std::size_t>(b)] = b % cfg.num_tasks;
    in.task = strata::from_vector<int64_t>(tasks, {B});
    in.q = strata::randn<float>({B, cfg.proprio_dim}, gen);
  }
  Tensor<float> noise_like(const Tensor<float>& x) { return strata::randn<float>(x.shape(), gen); }
  geolam::WamTargets<float> targets() {
    const int64_t B = in.x_act.size(0);
    geolam::WamTargets<float> t;
    t.u_vid = noise_like(in.v_plus_s);
    if (cfg.latent) t.u_lat = noise_like(in.x_lat);
    t.u_act = noise_like(in.x_act);
    t.action_mask = strata::ones<float>({B, cfg.horizon});
    return t;
  }
};

std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "(no exception)";
}

// ---- configuration

TEST(WamConfig, PresetsValidateAndRoundTripThroughJson) {
  for (const char* name : {"tiny", "small"}) {
    geolam::WamConfig c = geolam::wam_preset(name);
    EXPECT_NO_THROW(c.validate()) << name;
    nlohmann::json j = c;
    geolam::WamConfig back = geolam::wam_preset("tiny");
    geolam::from_json(j, back);
    EXPECT_EQ(back, c) << name;
  }
  geolam::WamConfig small = geolam::wam_preset("small");
  EXPECT_EQ(small.video_width, 128);
  EXPECT_EQ(small.video_depth, 4);
  EXPECT_EQ(small.video_heads * small.video_head_dim, 128);
  EXPECT_THROW(geolam::wam_preset("huge"), std::invalid_argument);
  geolam::WamConfig c = geolam::wam_preset("tiny");
  EXPECT_NE(message_of([&] { geolam::from_json(nlohmann::json{{"depth", 3}}, c); }).find("unknown key 'depth'"),
            std::string::npos);
  EXPECT_NE(message_of([&] { geolam::from_json(nlohmann::json{{"latent", 1}}, c); }).find("must be a boolean"),
            std::string::npos);
}

TEST(WamConfig, MismatchedDiTsFailWithASentence) {
  geolam::WamConfig depth = tiny();
  depth.action_depth = 3;
  const std::string d = message_of([&] { depth.validate(); });
  EXPECT_NE(d.find("depths must be equal"), std::string::npos) << d;
  EXPECT_NE(d.find("video_depth 2 and action_depth 3"), std::string::npos) << d;
  geolam::WamConfig heads = tiny();
  heads.action_heads = 4;
  heads.action_head_dim = 8;  // same product 32, still a mismatch: the kernels need equal heads and head dim
  const std::string h = message_of([&] { heads.validate(); });
  EXPECT_NE(h.find("heads x head dim must match"), std::string::npos) << h;
  EXPECT_NE(h.find("video 2 x 16 and action 4 x 8"), std::string::npos) << h;
  // The model refuses to be built from it; widths alone may differ (tiny's do).
  strata::Generator gen(1);
  EXPECT_THROW(Model(depth, gen), std::invalid_argument);
  EXPECT_NE(tiny().video_width, tiny().action_width);
  EXPECT_NO_THROW(Model(tiny(), gen));
  // JSON edits are validated too.
  geolam::WamConfig c = tiny();
  EXPECT_THROW(geolam::from_json(nlohmann::json{{"video_head_dim", 8}}, c), std::invalid_argument);
}

TEST(WamConfig, BaselineHasNoLatentParametersAtAll) {
  strata::Generator gen(2);
  Model ours(tiny(true), gen), baseline(tiny(false), gen);
  int64_t latent_params = 0;
  for (const auto& [name, p] : baseline.named_parameters()) {
    EXPECT_EQ(name.find("latent"), std::string::npos) << name;
    if (name.find("latent") != std::string::npos) latent_params += p.numel();
  }
  EXPECT_EQ(latent_params, 0);
  int64_t ours_latent = 0;
  for (const auto& [name, p] : ours.named_parameters())
    if (name.find("latent") != std::string::npos) ours_latent += p.numel();
  EXPECT_GT(ours_latent, 0);  // positive control: the name filter finds them in ours
  EXPECT_EQ(ours.num_parameters() - baseline.num_parameters(), ours_latent);
  EXPECT_EQ(baseline.action->latent_proj, nullptr);
  EXPECT_EQ(baseline.action->latent_head, nullptr);
}

// ---- masks and C^t

TEST(WamModel, LatentVelocityIgnoresActionTokensWhileActionsReadLatents) {
  Fixture f;
  auto base = f.model.forward(f.in);
  geolam::WamInputs<float> act = f.in;
  act.x_act = f.noise_like(f.in.x_act);
  auto a = f.model.forward(act);
  EXPECT_LT(max_abs_diff(a.u_lat, base.u_lat), kSame) << "latent tokens read the action stream";
  EXPECT_GT(max_abs_diff(a.u_act, base.u_act), kChanged);  // the action tokens did change
  geolam::WamInputs<float> lat = f.in;
  lat.x_lat = f.noise_like(f.in.x_lat);
  auto l = f.model.forward(lat);
  EXPECT_GT(max_abs_diff(l.u_act, base.u_act), kChanged) << "action tokens do not read the latent tokens";
  EXPECT_GT(max_abs_diff(l.u_lat, base.u_lat), kChanged);
}

TEST(WamModel, FutureReadsTheAnchorButTheAnchorNeverReadsTheFuture) {
  Fixture f;
  auto base = f.model.forward(f.in);
  geolam::WamInputs<float> v0 = f.in;
  v0.v0 = f.noise_like(f.in.v0);
  auto a = f.model.forward(v0);
  EXPECT_GT(max_abs_diff(a.u_vid, base.u_vid), kChanged) << "future tokens do not read the anchor";
  geolam::WamInputs<float> fut = f.in;
  fut.v_plus_s = f.noise_like(f.in.v_plus_s);
  fut.s = strata::rand<float>({2}, f.gen);
  auto b = f.model.forward(fut);
  EXPECT_GT(max_abs_diff(b.u_vid, base.u_vid), kChanged);  // the future did change
  for (std::size_t i = 0; i < base.context.layers.size(); ++i) {
    EXPECT_LT(max_abs_diff(b.context.layers[i].keys, base.context.layers[i].keys), kSame) << "layer " << i;
    EXPECT_LT(max_abs_diff(b.context.layers[i].values, base.context.layers[i].values), kSame) << "layer " << i;
    // Positive control: the same comparison sees V_0.
    EXPECT_GT(max_abs_diff(a.context.layers[i].keys, base.context.layers[i].keys), kChanged) << "layer " << i;
  }
  EXPECT_LT(max_abs_diff(b.u_act, base.u_act), kSame);  // so the Action DiT cannot see V_+ either
  // C^t depends on ℓ as well.
  geolam::WamInputs<float> task = f.in;
  task.task = strata::tensor<int64_t>({1, 0}, {2});
  EXPECT_GT(max_abs_diff(f.model.forward(task).context.layers[0].values, base.context.layers[0].values), kChanged);
}

TEST(WamModel, JointAnchorKeysAndValuesEqualAStandAloneAnchorPass) {
  Fixture f;
  auto joint = f.model.forward(f.in);
  auto alone = f.model.video->anchor(f.in.v0, f.in.task);
  ASSERT_EQ(alone.layers.size(), static_cast<std::size_t>(f.cfg.video_depth));
  for (std::size_t i = 0; i < alone.layers.size(); ++i) {
    EXPECT_EQ(alone.layers[i].keys.shape(), (strata::Shape{2, f.cfg.video_heads, 16, f.cfg.video_head_dim}));
    EXPECT_LT(max_abs_diff(joint.context.layers[i].keys, alone.layers[i].keys), 1e-5f) << "layer " << i;
    EXPECT_LT(max_abs_diff(joint.context.layers[i].values, alone.layers[i].values), 1e-5f) << "layer " << i;
  }
  // Positive control: layers differ from each other (the comparison is not trivially met).
  EXPECT_GT(max_abs_diff(alone.layers[0].keys, alone.layers[1].keys), kChanged);
}

TEST(WamModel, PerturbingEachLayersCacheAloneChangesTheOutput) {
  Fixture f;
  auto ctx = f.model.video->anchor(f.in.v0, f.in.task);
  auto run = [&](const geolam::AnchorContext<float>& c) {
    return f.model.action->forward(c, f.in.x_lat, f.in.x_act, f.in.tau, f.in.task, f.in.q);
  };
  auto base = run(ctx);
  auto same = run(ctx);
  EXPECT_EQ(max_abs_diff(same.u_act, base.u_act), 0.0f);  // deterministic: any change below is the perturbation
  for (std::size_t i = 0; i < ctx.layers.size(); ++i) {
    for (bool keys : {true, false}) {
      geolam::AnchorContext<float> p = ctx;
      Tensor<float>& t = keys ? p.layers[i].keys : p.layers[i].values;
      t = t + f.noise_like(t);
      auto out = run(p);
      EXPECT_GT(max_abs_diff(out.u_act, base.u_act), kChanged) << "layer " << i << (keys ? " keys" : " values");
      EXPECT_GT(max_abs_diff(out.u_lat, base.u_lat), kChanged) << "layer " << i << (keys ? " keys" : " values");
    }
  }
}

// ---- cached inference

TEST(WamModel, CachedVelocityEqualsTheTrainingForwardForAnyFuture) {
  Fixture f;
  auto ctx = f.model.video->anchor(f.in.v0, f.in.task);
  auto cached = f.model.action->forward(ctx, f.in.x_lat, f.in.x_act, f.in.tau, f.in.task, f.in.q);
  for (int trial = 0; trial < 2; ++trial) {
    geolam::WamInputs<float> in = f.in;
    in.v_plus_s = f.noise_like(f.in.v_plus_s) * 3.0f;
    in.s = strata::rand<float>({2}, f.gen);
    auto train = f.model.forward(in);
    EXPECT_LT(max_abs_diff(train.u_lat, cached.u_lat), 1e-5f);
    EXPECT_LT(max_abs_diff(train.u_act, cached.u_act), 1e-5f);
  }
  // The sampler is that velocity integrated: one Euler step from τ = 1 is x1 − v(x1, 1).
  geolam::WamInputs<float> at1 = f.in;
  at1.tau = strata::ones<float>({2});
  auto v1 = f.model.forward(at1);
  auto one = f.model.sample(f.in.v0, f.in.task, f.in.q, f.in.x_lat, f.in.x_act, 1);
  EXPECT_LT(max_abs_diff(one.actions, f.in.x_act - v1.u_act), 1e-5f);
  EXPECT_LT(max_abs_diff(one.latent, f.in.x_lat - v1.u_lat), 1e-5f);
  EXPECT_GT(max_abs_diff(one.actions, f.in.x_act), kChanged);  // it moved
}

TEST(WamModel, ExactlyOneAnchorPassPerReplan) {
  Fixture f;
  const int64_t before = f.model.video->anchor_passes();
  auto a = f.model.sample(f.in.v0, f.in.task, f.in.q, f.in.x_lat, f.in.x_act, 10);
  EXPECT_EQ(f.model.video->anchor_passes() - before, 1);
  f.model.sample(f.in.v0, f.in.task, f.in.q, f.in.x_lat, f.in.x_act, 3);
  EXPECT_EQ(f.model.video->anchor_passes() - before, 2);
  // Positive control: recomputing the anchor at every step counts 10 passes, and gives the same chunk.
  auto r = f.model.sample(f.in.v0, f.in.task, f.in.q, f.in.x_lat, f.in.x_act, 10, /*recompute_anchor=*/true);
  EXPECT_EQ(f.model.video->anchor_passes() - before, 12);
  EXPECT_LT(max_abs_diff(r.actions, a.actions), 1e-5f);
  EXPECT_LT(max_abs_diff(r.latent, a.latent), 1e-5f);
  EXPECT_FALSE(a.actions.requires_grad());  // inference records no graph
}

TEST(WamModel, BaselineSamplesActionsWithoutLatentTokens) {
  Fixture f(/*latent=*/false);
  auto p = f.model.forward(f.in);
  EXPECT_FALSE(p.u_lat.defined());
  EXPECT_EQ(p.u_act.shape(), (strata::Shape{2, f.cfg.horizon, f.cfg.action_dim}));
  auto s = f.model.sample(f.in.v0, f.in.task, f.in.q, f.gen, 4);
  EXPECT_FALSE(s.latent.defined());
  EXPECT_EQ(s.actions.shape(), (strata::Shape{2, f.cfg.horizon, f.cfg.action_dim}));
  auto l = geolam::wam_loss(f.cfg, p.u_vid, p.u_lat, p.u_act, f.targets());
  EXPECT_FALSE(l.lat.defined());
  EXPECT_NEAR(l.total.item(), l.vid.item() + l.act.item(), 1e-5);
  // The baseline's actions still read C^t (it is Fast-WAM, not a blind policy).
  geolam::WamInputs<float> v0 = f.in;
  v0.v0 = f.noise_like(f.in.v0);
  EXPECT_GT(max_abs_diff(f.model.forward(v0).u_act, p.u_act), kChanged);
}

// ---- gradient routing per loss

geolam::WamLosses<float> losses(Fixture& f, const geolam::WamTargets<float>& t) {
  auto p = f.model.forward(f.in);
  return geolam::wam_loss(f.cfg, p.u_vid, p.u_lat, p.u_act, t);
}

TEST(WamModel, VideoLossUpdatesOnlyTheVideoDiT) {
  Fixture f;
  auto t = f.targets();
  f.model.zero_grad();
  losses(f, t).vid.backward();
  for (const auto& [name, p] : f.model.action->named_parameters()) EXPECT_EQ(grad_norm(p), 0.0) << name;
  EXPECT_GT(grad_norm_under(f.model, "video_dit.blocks.0."), 0.0);
  EXPECT_GT(grad_norm_under(f.model, "video_dit.final_layer."), 0.0);
}

TEST(WamModel, LatentLossSkipsTheActionPathAndReachesEarlyVideoLayers) {
  Fixture f;
  auto t = f.targets();
  f.model.zero_grad();
  losses(f, t).lat.backward();
  EXPECT_EQ(grad_norm_under(f.model, "action_dit.action_encoder."), 0.0);
  EXPECT_EQ(grad_norm_under(f.model, "action_dit.action_head."), 0.0);
  EXPECT_EQ(grad_norm(f.model.action->action_pos), 0.0);
  // Through C^t into the Video DiT: its first layer, but not its video head.
  EXPECT_GT(grad_norm_under(f.model, "video_dit.blocks.0."), 0.0);
  EXPECT_GT(grad_norm_under(f.model, "video_dit.patch_embed."), 0.0);
  EXPECT_EQ(grad_norm_under(f.model, "video_dit.final_layer."), 0.0);
  EXPECT_GT(grad_norm_under(f.model, "action_dit.latent_proj."), 0.0);
  EXPECT_GT(grad_norm_under(f.model, "action_dit.latent_head."), 0.0);
}

TEST(WamModel, ActionLossReachesTheLatentProjectionAndTheVideoDiT) {
  Fixture f;
  auto t = f.targets();
  f.model.zero_grad();
  losses(f, t).act.backward();
  EXPECT_GT(grad_norm_under(f.model, "action_dit.latent_proj."), 0.0);
  EXPECT_GT(grad_norm(f.model.action->latent_pos), 0.0);
  EXPECT_GT(grad_norm_under(f.model, "action_dit.action_encoder."), 0.0);
  EXPECT_GT(grad_norm_under(f.model, "video_dit.blocks.0."), 0.0);
  EXPECT_EQ(grad_norm_under(f.model, "action_dit.latent_head."), 0.0);
  EXPECT_EQ(grad_norm_under(f.model, "video_dit.final_layer."), 0.0);
}

// ---- the masked loss

TEST(WamLoss, PaddedStepsLeaveLossAndGradientsUnchanged) {
  Fixture f;
  auto t = f.targets();
  // Sample 1's last three steps are hold padding.
  for (int64_t h = 7; h < 10; ++h) t.action_mask.set({1, h}, 0.0f);
  auto pred = f.model.forward(f.in);
  auto grads_of = [&](const geolam::WamTargets<float>& tt) {
    f.model.zero_grad();
    auto p = f.model.forward(f.in);
    auto l = geolam::wam_loss(f.cfg, p.u_vid, p.u_lat, p.u_act, tt);
    l.total.backward();
    std::vector<Tensor<float>> g;
    for (const auto& p2 : f.model.parameters()) g.push_back(p2.grad().defined() ? p2.grad().clone() : Tensor<float>{});
    return std::make_pair(l.act.item(), g);
  };
  auto [base_loss, base_grads] = grads_of(t);
  // The loss is the mean over the 2·10·4 − 3·4 valid elements.
  double sum = 0;
  const Tensor<float> ua = pred.u_act.contiguous(), ta = t.u_act.contiguous();
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t h = 0; h < 10; ++h)
      for (int64_t k = 0; k < 4; ++k) {
        if (b == 1 && h >= 7) continue;
        const double d = ua.data()[(b * 10 + h) * 4 + k] - ta.data()[(b * 10 + h) * 4 + k];
        sum += d * d;
      }
  EXPECT_NEAR(base_loss, sum / 68.0, 1e-5);
  geolam::WamTargets<float> padded = t;
  padded.u_act = t.u_act.clone();
  for (int64_t h = 7; h < 10; ++h)
    for (int64_t k = 0; k < 4; ++k) padded.u_act.set({1, h, k}, k == 0 ? INFINITY : 100.0f);
  auto [pad_loss, pad_grads] = grads_of(padded);
  EXPECT_EQ(pad_loss, base_loss);
  for (std::size_t i = 0; i < base_grads.size(); ++i) {
    ASSERT_EQ(pad_grads[i].defined(), base_grads[i].defined()) << "parameter " << i;
    if (base_grads[i].defined()) {
      EXPECT_EQ(max_abs_diff(pad_grads[i], base_grads[i]), 0.0f) << "parameter " << i;
    }
  }
  // Positive control: the same change at a recorded step does move the loss.
  geolam::WamTargets<float> valid = t;
  valid.u_act = t.u_act.clone();
  valid.u_act.set({1, 6, 0}, 100.0f);
  EXPECT_GT(grads_of(valid).first, base_loss + 1.0);
}

TEST(WamLoss, TotalWeighsTheThreeTerms) {
  Fixture f;
  f.cfg.lambda_vid = 0.5;
  f.cfg.lambda_lat = 2.0;
  f.cfg.lambda_act = 3.0;
  auto l = losses(f, f.targets());
  EXPECT_NEAR(l.total.item(), 0.5 * l.vid.item() + 2.0 * l.lat.item() + 3.0 * l.act.item(), 1e-4);
  EXPECT_GT(l.lat.item(), 0.0f);
  EXPECT_THROW(geolam::masked_mse(l.vid, l.act.reshape({1})), std::invalid_argument);
}

// ---- bad input

TEST(WamModel, BadInputFailsWithASentence) {
  Fixture f;
  geolam::WamInputs<float> in = f.in;
  in.v_plus_s = strata::randn<float>({2, 3, 16, 32}, f.gen);  // 3 future frames for a T = 2 model
  const std::string m = message_of([&] { f.model.forward(in); });
  EXPECT_NE(m.find("noisy future tokens"), std::string::npos) << m;
  EXPECT_NE(m.find("[2,2,16,32]"), std::string::npos) << m;
  in = f.in;
  in.task = strata::tensor<int64_t>({0, 5}, {2});
  EXPECT_NE(message_of([&] { f.model.forward(in); }).find("task index 5"), std::string::npos);
  in = f.in;
  in.x_lat = Tensor<float>{};
  EXPECT_NE(message_of([&] { f.model.forward(in); }).find("noisy latent action"), std::string::npos);
  geolam::AnchorContext<float> shallow = f.model.video->anchor(f.in.v0, f.in.task);
  shallow.layers.pop_back();
  EXPECT_NE(message_of([&] {
              f.model.action->forward(shallow, f.in.x_lat, f.in.x_act, f.in.tau, f.in.task, f.in.q);
            }).find("C^t has 1 layers"),
            std::string::npos);
}

}  // namespace
