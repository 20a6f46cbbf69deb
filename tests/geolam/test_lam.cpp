// The latent-action model: config, objective names and the λ_geo schedule;
// shapes and parameter counts; where gradient goes (IDM/FDM/projector yes,
// the frozen GFM never; L_pixel through the frozen decoder into both residual
// heads; L_geo never into the FDM or the residual heads; feature objectives
// into their own level only); invalid regions; the IDM reading only
// S^{t+k} − S^t; seeds; a finite-difference check in double; and the
// exported encoder (bit-identical codes, every corruption named).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <strata/strata.hpp>

#include "geolam_test_helpers.hpp"
#include "geolam/lam/lam_eval.hpp"
#include "geolam/lam/lam_export.hpp"
#include "geolam/lam/latent_action_model.hpp"

using namespace geolam;
using strata::Tensor;
namespace fs = std::filesystem;

namespace {

using geolam::test::bitwise_equal;
using geolam::test::block_params;
using geolam::test::error_of;

fs::path lam_temp_path(const std::string& name) { return geolam::test::temp_path("lam", name); }

// A GFM small enough for finite differences: 16×16 images, 4×4 patches -> 16 tokens of width 16.
GfmConfig micro_gfm() { return geolam::test::narrow_gfm_config(16, 4, 16); }

LamConfig micro_lam() {
  LamConfig c;
  c.width = 16;
  c.num_heads = 2;
  c.mlp_ratio = 2;
  c.idm_blocks = 1;
  c.fdm_blocks = 1;
  c.num_actions = 4;
  c.code_dim = 8;
  c.geo_width = 8;
  c.geo_heads = 2;
  c.regions_h = 2;
  c.regions_w = 2;
  c.token_channels = 7;
  return c;
}

template <class T>
struct Micro {
  std::shared_ptr<GeometricModel<T>> gfm;
  std::shared_ptr<LatentActionModel<T>> lam;
};

template <class T = float>
Micro<T> make_micro(uint64_t seed = 7, LamConfig lc = micro_lam()) {
  strata::Generator gen(seed);
  Micro<T> m;
  m.gfm = std::make_shared<GeometricModel<T>>(micro_gfm(), gen);
  m.lam = std::make_shared<LatentActionModel<T>>(lc, m.gfm, gen);
  return m;
}

// Two endpoints that differ, teacher tokens, and some invalid regions.
template <class T = float>
LamBatch<T> make_batch(int64_t b = 2, uint64_t seed = 11) {
  strata::Generator gen(seed);
  LamBatch<T> batch;
  const int64_t s = micro_gfm().image_size, r = micro_lam().regions();
  batch.image_t = strata::rand<T>({b, 3, s, s}, gen);
  batch.image_tk = strata::rand<T>({b, 3, s, s}, gen);
  batch.tokens = strata::randn<T>({b, r, 7}, gen);
  std::vector<T> valid(static_cast<std::size_t>(b * r), T(1));
  valid[1] = T(0);  // clip 0, region 1
  if (b > 1) valid[static_cast<std::size_t>(r + 3)] = T(0);  // clip 1, region 3
  batch.valid = strata::from_vector<T>(valid, {b, r});
  return batch;
}

template <class T>
std::map<std::string, Tensor<T>> params_of(const strata::nn::Module<T>& m) {
  std::map<std::string, Tensor<T>> out;
  for (const auto& [name, p] : m.named_parameters()) out.emplace(name, p);
  return out;
}

template <class T>
double grad_abs_sum(const Tensor<T>& p) {
  Tensor<T> g = p.grad();
  if (!g.defined()) return 0.0;
  double s = 0;
  for (T v : g.to_vector()) s += std::fabs(static_cast<double>(v));
  return s;
}

// Sum of |grad| over the parameters whose name starts with `prefix`.
template <class T>
double grad_of(const LatentActionModel<T>& m, const std::string& prefix) {
  double s = 0;
  int found = 0;
  for (const auto& [name, p] : m.named_parameters())
    if (name.rfind(prefix, 0) == 0) {
      s += grad_abs_sum(p);
      ++found;
    }
  EXPECT_GT(found, 0) << "no parameter starts with " << prefix;
  return s;
}

// A cross MultiHeadAttention from width kv to width d: q, kv, proj.
int64_t cross_params(int64_t d, int64_t kv) { return (d * d + d) + (kv * 2 * d + 2 * d) + (d * d + d); }

// Counted from the architecture description, independently of the modules.
std::map<std::string, int64_t> expected_params(const LamConfig& c, int64_t gfm_width) {
  const int64_t C = gfm_width, D = c.width, H = c.mlp_ratio * D, A = c.num_actions, K = c.code_dim, G = c.geo_width;
  std::map<std::string, int64_t> n;
  n["state_encoder"] = 2 * (2 * C) + (2 * C * D + D) + (D * D + D);
  n["idm"] = (D * D + D) + 2 * D + c.idm_blocks * block_params(D, H) + 2 * D + A * D + cross_params(D, D);
  n["bottleneck"] = 2 * D + (D * K + K) + (K * D + D);
  n["fdm"] = 2 * D + c.fdm_blocks * (block_params(D, H) + 2 * D + cross_params(D, D)) + 2 * D;
  n["residual"] = 2 * (D * C + C);
  n["geo"] = c.regions() * G + 2 * D + cross_params(G, D) + 2 * G + (G * c.token_channels + c.token_channels);
  return n;
}

}  // namespace

TEST(LamConfig, PresetsJsonAndValidation) {
  LamConfig tiny = lam_preset("tiny"), small = lam_preset("small");
  EXPECT_EQ(tiny.num_actions, 4);
  EXPECT_EQ(tiny.code_dim, 32);
  EXPECT_EQ(tiny.regions(), 16);
  EXPECT_EQ(small.width, 128);
  EXPECT_EQ(small.idm_blocks, 4);
  LamConfig back;
  from_json(nlohmann::json(small), back);
  EXPECT_EQ(back, small);
  LamConfig edited = tiny;
  from_json(nlohmann::json{{"idm_blocks", 8}}, edited);
  EXPECT_EQ(edited.idm_blocks, 8);
  EXPECT_EQ(edited.width, tiny.width);
  auto message = [](const nlohmann::json& j) {
    return error_of([&] {
      LamConfig c;
      from_json(j, c);
    });
  };
  EXPECT_NE(message({{"widht", 64}}).find("widht"), std::string::npos);
  EXPECT_NE(message({{"num_heads", 5}}).find("num_heads"), std::string::npos);
  EXPECT_NE(message({{"geo_width", 6}}).find("geo_width"), std::string::npos);
  EXPECT_NE(message({{"code_dim", 0}}).find("code_dim"), std::string::npos);
  EXPECT_NE(message({{"width", 1.5}}).find("width"), std::string::npos);
  EXPECT_THROW(lam_preset("huge"), std::invalid_argument);
}

TEST(LamObjective, NamesAndGeometrySchedule) {
  for (LamObjective o : {LamObjective::full, LamObjective::pixel_only, LamObjective::feature_f0,
                         LamObjective::feature_f1, LamObjective::feature_f01})
    EXPECT_EQ(parse_objective(objective_name(o)), o);
  EXPECT_EQ(objective_name(LamObjective::pixel_only), "pixel");
  EXPECT_EQ(parse_objective("feature-f01"), LamObjective::feature_f01);
  EXPECT_NE(error_of([] { parse_objective("geo"); }).find("feature-f0"), std::string::npos);
  // the paper's schedule: 0 for 10k steps, then linear to 1 over 1k
  EXPECT_EQ(lambda_geo(0, 10000, 1000), 0.0);
  EXPECT_EQ(lambda_geo(9999, 10000, 1000), 0.0);
  EXPECT_EQ(lambda_geo(10000, 10000, 1000), 0.0);
  EXPECT_DOUBLE_EQ(lambda_geo(10250, 10000, 1000), 0.25);
  EXPECT_DOUBLE_EQ(lambda_geo(10500, 10000, 1000), 0.5);
  EXPECT_EQ(lambda_geo(11000, 10000, 1000), 1.0);
  EXPECT_EQ(lambda_geo(200000, 10000, 1000), 1.0);
  EXPECT_EQ(lambda_geo(4, 5, 0), 0.0);
  EXPECT_EQ(lambda_geo(5, 5, 0), 1.0);
  EXPECT_THROW(lambda_geo(0, -1, 10), std::invalid_argument);
}

TEST(LatentActionModel, ShapesAndParameterCounts) {
  auto m = make_micro();
  const LamConfig& c = m.lam->config();
  auto expect = expected_params(c, micro_gfm().width);
  int64_t total = 0;
  for (const auto& [name, child] : m.lam->named_children()) {
    ASSERT_TRUE(expect.count(name)) << "unexpected submodule " << name;
    EXPECT_EQ(child->num_parameters(), expect[name]) << name;
    total += expect[name];
  }
  EXPECT_EQ(m.lam->named_children().size(), expect.size());
  EXPECT_EQ(m.lam->num_parameters(), total);  // the frozen GFM is not among them
  EXPECT_EQ(m.lam->trainable_named_parameters().size(), m.lam->named_parameters().size());

  LamBatch<float> batch = make_batch(3);
  LamForward<float> f = m.lam->forward(batch.image_t, batch.image_tk);
  const int64_t n = micro_gfm().tokens();
  EXPECT_EQ(f.s_t.shape(), strata::Shape({3, n, c.width}));
  EXPECT_EQ(f.code.shape(), strata::Shape({3, c.num_actions, c.code_dim}));
  EXPECT_EQ(f.z.shape(), strata::Shape({3, c.num_actions, c.width}));
  EXPECT_EQ(f.f_hat.f0.shape(), strata::Shape({3, n, micro_gfm().width}));
  EXPECT_EQ(f.f_hat.f1.shape(), f.f_hat.f0.shape());
  EXPECT_EQ(f.image.shape(), batch.image_t.shape());
  EXPECT_EQ(m.lam->predict_geometry(f.z).shape(), strata::Shape({3, c.regions(), 7}));
  EXPECT_EQ(m.lam->encode(batch.image_t, batch.image_tk).shape(), f.code.shape());
  // predict_image(I^t, encode(I^t, I^{t+k})) is the forward pass's Î
  EXPECT_TRUE(bitwise_equal(m.lam->predict_image(batch.image_t, f.code), f.image));
  // ... and the FDM reads the code: another code, another prediction
  Tensor<float> other = m.lam->predict_image(batch.image_t, strata::add(f.code, strata::scalar<float>(1.0f)));
  EXPECT_GT(strata::max(strata::abs(strata::sub(other, f.image))).item(), 1e-5f);

  // the tiny preset builds on the tiny GFM (small is the same code at other sizes, and slow to build under ASan)
  for (const char* preset : {"tiny"}) {
    strata::Generator gen(1);
    auto gfm = std::make_shared<GeometricModel<float>>(gfm_preset(preset), gen);
    LatentActionModel<float> lam(lam_preset(preset), gfm, gen);
    int64_t want = 0;
    for (const auto& [name, count] : expected_params(lam_preset(preset), gfm->config().width)) want += count;
    EXPECT_EQ(lam.num_parameters(), want) << preset;
  }
}

TEST(LatentActionModel, GradientReachesEveryTrainablePartAndNeverTheGfm) {
  auto m = make_micro();
  for (const auto& p : m.gfm->parameters()) EXPECT_FALSE(p.requires_grad());
  LamLosses<float> l = m.lam->losses(make_batch(), LamObjective::full, 1.0, 1.0);
  ASSERT_TRUE(std::isfinite(l.pixel) && std::isfinite(l.geo));
  EXPECT_TRUE(std::isnan(l.feature));
  EXPECT_NEAR(static_cast<double>(l.total.item()), l.pixel + l.geo, 1e-6);
  l.total.backward();
  for (const auto& [name, p] : m.lam->named_parameters()) EXPECT_GT(grad_abs_sum(p), 0.0) << name;
  for (const auto& [name, p] : m.gfm->named_parameters()) EXPECT_FALSE(p.grad().defined()) << name;
}

TEST(LatentActionModel, PixelLossReachesBothResidualHeadsThroughTheFrozenDecoder) {
  auto m = make_micro();
  LamLosses<float> l = m.lam->losses(make_batch(), LamObjective::pixel_only, 1.0, 1.0);
  EXPECT_TRUE(std::isnan(l.geo));  // the pixel row never reads the teacher
  l.total.backward();
  // h_0 feeds the decoder directly, h_1 through the deep propagator and the decoder
  EXPECT_GT(grad_of(*m.lam, "residual.0."), 0.0);
  EXPECT_GT(grad_of(*m.lam, "residual.1."), 0.0);
  EXPECT_GT(grad_of(*m.lam, "fdm."), 0.0);
  EXPECT_GT(grad_of(*m.lam, "idm."), 0.0);
  EXPECT_EQ(grad_of(*m.lam, "geo."), 0.0);
  for (const auto& p : m.gfm->parameters()) EXPECT_FALSE(p.grad().defined());
}

TEST(LatentActionModel, GeometryLossNeverReachesTheFdmOrResidualHeads) {
  auto m = make_micro();
  // λ_pixel = 0: the total is L_geo alone, through the real training path
  LamLosses<float> l = m.lam->losses(make_batch(), LamObjective::full, 0.0, 1.0);
  l.total.backward();
  EXPECT_EQ(grad_of(*m.lam, "fdm."), 0.0);
  EXPECT_EQ(grad_of(*m.lam, "residual."), 0.0);
  EXPECT_GT(grad_of(*m.lam, "idm."), 0.0);
  EXPECT_GT(grad_of(*m.lam, "state_encoder."), 0.0);
  EXPECT_GT(grad_of(*m.lam, "bottleneck."), 0.0);
  EXPECT_GT(grad_of(*m.lam, "geo."), 0.0);
}

TEST(LatentActionModel, GeometryLossCountsValidRegionsOnly) {
  auto m = make_micro();
  LamBatch<float> batch = make_batch();
  LamForward<float> f = m.lam->forward(batch.image_t, batch.image_tk);
  Tensor<float> m_hat = m.lam->predict_geometry(f.z);
  const float loss = m.lam->geometry_loss(m_hat, batch.tokens, batch.valid).item();
  // by hand: the mean over valid regions' channels
  const auto p = m_hat.to_vector(), t = batch.tokens.to_vector(), v = batch.valid.to_vector();
  double sum = 0;
  int64_t count = 0;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (v[i] == 0) continue;
    ++count;
    for (std::size_t c = 0; c < 7; ++c) sum += std::pow(double(p[i * 7 + c]) - double(t[i * 7 + c]), 2);
  }
  EXPECT_NEAR(loss, sum / double(count * 7), 1e-5);

  // garbage (even NaN) in invalid regions changes neither the loss nor its gradient
  auto geo_grads = [&](const Tensor<float>& tokens) {
    m.lam->zero_grad();
    LamBatch<float> b = batch;
    b.tokens = tokens;
    LamLosses<float> l = m.lam->losses(b, LamObjective::full, 0.0, 1.0);
    l.total.backward();
    std::vector<float> out{static_cast<float>(l.geo)};
    for (const auto& [name, q] : m.lam->named_parameters())
      if (q.grad().defined())
        for (float g : q.grad().to_vector()) out.push_back(g);
    return out;
  };
  std::vector<float> dirty = batch.tokens.to_vector();
  for (std::size_t c = 0; c < 7; ++c) {
    dirty[1 * 7 + c] = 1e6f;
    dirty[(micro_lam().regions() + 3) * 7 + c] = std::nanf("");
  }
  EXPECT_EQ(geo_grads(batch.tokens), geo_grads(strata::from_vector<float>(dirty, batch.tokens.shape())));

  // no valid region: L_geo is 0, not NaN
  EXPECT_EQ(m.lam->geometry_loss(m_hat, batch.tokens, strata::zeros<float>(batch.valid.shape())).item(), 0.0f);
  // a valid mask that is not 0/1, or tokens of the wrong region count, are errors
  LamBatch<float> bad = batch;
  bad.valid = strata::full<float>(batch.valid.shape(), 0.5f);
  EXPECT_NE(error_of([&] { m.lam->losses(bad, LamObjective::full, 1.0, 1.0); }).find("0 or 1"), std::string::npos);
  bad = batch;
  bad.tokens = strata::zeros<float>({2, 16, 7});
  EXPECT_NE(error_of([&] { m.lam->losses(bad, LamObjective::full, 1.0, 1.0); }).find("tokens"), std::string::npos);
  bad = batch;
  bad.valid = Tensor<float>();
  EXPECT_NE(error_of([&] { m.lam->losses(bad, LamObjective::full, 1.0, 1.0); }).find("together"), std::string::npos);
  // without a teacher the full objective is the pixel loss
  LamBatch<float> video{batch.image_t, batch.image_tk, {}, {}};
  LamLosses<float> l = m.lam->losses(video, LamObjective::full, 1.0, 1.0);
  EXPECT_TRUE(std::isnan(l.geo));
  EXPECT_FLOAT_EQ(l.total.item(), static_cast<float>(l.pixel));
}

TEST(LatentActionModel, IdmSeesOnlyTheStateDifference) {
  auto m = make_micro();
  const int64_t n = micro_gfm().tokens(), d = micro_lam().width;
  // multiples of 1/8 below 8 in magnitude: every sum and difference below is exact in float
  strata::Generator gen(3);
  auto dyadic = [&](float scale) {
    std::vector<float> v = strata::randint<float>(-16, 17, {2, n, d}, gen).to_vector();
    for (float& x : v) x *= scale / 8.0f;
    return strata::from_vector<float>(v, {2, n, d});
  };
  Tensor<float> s = dyadic(1), delta = dyadic(0.5f), shift = dyadic(2), other = dyadic(0.5f);
  Tensor<float> code = m.lam->encode_states(s, strata::add(s, delta));
  Tensor<float> shifted = m.lam->encode_states(strata::add(s, shift), strata::add(strata::add(s, shift), delta));
  EXPECT_TRUE(bitwise_equal(code, shifted));
  Tensor<float> moved = m.lam->encode_states(s, strata::add(s, other));
  EXPECT_GT(strata::max(strata::abs(strata::sub(code, moved))).item(), 1e-4f);
  // no motion, no matter the state: the same code for every scene
  EXPECT_TRUE(bitwise_equal(m.lam->encode_states(s, s), m.lam->encode_states(shift, shift)));
}

TEST(LatentActionModel, DeterministicInTheSeed) {
  auto a = make_micro(5), b = make_micro(5), c = make_micro(6);
  auto pa = params_of(*a.lam), pb = params_of(*b.lam), pc = params_of(*c.lam);
  bool any_differs = false;
  for (const auto& [name, p] : pa) {
    EXPECT_TRUE(bitwise_equal(p, pb.at(name))) << name;
    any_differs = any_differs || !bitwise_equal(p, pc.at(name));
  }
  EXPECT_TRUE(any_differs);
  LamBatch<float> batch = make_batch();
  LamLosses<float> la = a.lam->losses(batch, LamObjective::full, 1.0, 0.5);
  LamLosses<float> lb = b.lam->losses(batch, LamObjective::full, 1.0, 0.5);
  EXPECT_EQ(la.total.item(), lb.total.item());
  EXPECT_EQ(la.pixel, lb.pixel);
  EXPECT_EQ(la.geo, lb.geo);
}

TEST(LatentActionModel, FeatureObjectivesTouchOnlyTheirLevels) {
  struct Row {
    LamObjective objective;
    bool h0, h1;
  };
  for (Row row : {Row{LamObjective::feature_f0, true, false}, Row{LamObjective::feature_f1, false, true},
                  Row{LamObjective::feature_f01, true, true}}) {
    auto m = make_micro();
    LamBatch<float> batch = make_batch();
    LamLosses<float> l = m.lam->losses(batch, row.objective, 1.0, 1.0);
    const std::string name = objective_name(row.objective);
    EXPECT_TRUE(std::isnan(l.pixel) && std::isnan(l.geo)) << name;
    // the value: MSE(F̂_ℓ, F_ℓ^{t+k}) on the named levels, averaged
    LamForward<float> f = m.lam->forward(batch.image_t, batch.image_tk);
    double want = 0;
    if (row.h0) want += strata::mse_loss(f.f_hat.f0, f.f_tk.f0).item();
    if (row.h1) want += strata::mse_loss(f.f_hat.f1, f.f_tk.f1).item();
    want /= (row.h0 && row.h1) ? 2.0 : 1.0;
    EXPECT_NEAR(l.feature, want, 1e-6 * std::max(1.0, want)) << name;
    l.total.backward();
    EXPECT_EQ(grad_of(*m.lam, "residual.0.") > 0, row.h0) << name;
    EXPECT_EQ(grad_of(*m.lam, "residual.1.") > 0, row.h1) << name;
    EXPECT_GT(grad_of(*m.lam, "fdm."), 0.0) << name;
    EXPECT_GT(grad_of(*m.lam, "idm."), 0.0) << name;
    // the state encoder still reads both levels: its first layer takes [F0; F1]
    EXPECT_EQ(m.lam->state_encoder->mlp->fc1->in_features(), 2 * micro_gfm().width);
    EXPECT_EQ(grad_of(*m.lam, "geo."), 0.0) << name;
  }
}

// Finite differences in double of the full loss with respect to a few
// elements of trainable parameters on both sides of the bottleneck.
TEST(LatentActionModel, GradcheckOfTheFullLossInDouble) {
  auto m = make_micro<double>(9);
  LamBatch<double> batch = make_batch<double>(1, 13);
  auto loss = [&] { return m.lam->losses(batch, LamObjective::full, 1.0, 0.7).total; };
  loss().backward();
  auto params = params_of(*m.lam);
  const double eps = 1e-6;
  for (const char* name : {"state_encoder.mlp.fc1.weight", "idm.queries", "bottleneck.compress.weight",
                           "fdm.blocks.0.cross_attn.kv.weight", "residual.1.weight", "geo.head.weight"}) {
    ASSERT_TRUE(params.count(name)) << name;
    Tensor<double> p = params.at(name);
    const std::vector<double> g = p.grad().to_vector();
    for (int64_t i : {int64_t(1), p.numel() / 2 + 1}) {
      auto at = [&](double delta) {
        strata::NoGradGuard ng;
        double* d = p.data();
        const double old = d[i];
        d[i] = old + delta;
        const double v = loss().item();
        d[i] = old;
        return v;
      };
      const double numeric = (at(eps) - at(-eps)) / (2 * eps);
      EXPECT_NEAR(g[static_cast<std::size_t>(i)], numeric, 1e-6 + 1e-4 * std::fabs(numeric)) << name << "[" << i << "]";
    }
  }
}

TEST(LatentActionModel, RejectsBadInput) {
  auto m = make_micro();
  LamBatch<float> batch = make_batch();
  Tensor<float> small = strata::zeros<float>({2, 3, 8, 8});
  EXPECT_NE(error_of([&] { m.lam->encode(batch.image_t, small); }).find("same shape"), std::string::npos);
  EXPECT_NE(error_of([&] { m.lam->encode(small, small); }).find("[B, 3, 16, 16]"), std::string::npos);
  EXPECT_NE(error_of([&] { m.lam->predict_image(batch.image_t, strata::zeros<float>({2, 4, 5})); }).find("code"),
            std::string::npos);
  strata::Generator gen(1);
  EXPECT_NE(error_of([&] { LatentActionModel<float>(micro_lam(), nullptr, gen); }).find("null"), std::string::npos);
}

TEST(LatentActionEncoder, RoundTripGivesBitIdenticalCodes) {
  auto m = make_micro();
  // train-like edits first, so the file is not just the seed's init
  {
    LamLosses<float> l = m.lam->losses(make_batch(), LamObjective::full, 1.0, 1.0);
    l.total.backward();
    strata::NoGradGuard ng;
    for (auto& p : m.lam->parameters())
      if (p.grad().defined()) p.sub_(strata::mul(p.grad(), strata::scalar<float>(0.1f)));
  }
  const fs::path path = lam_temp_path("encoder.safetensors");
  const std::string hash = save_latent_action_encoder(path.string(), *m.lam, {{"run", "test"}});
  LatentActionEncoder enc = LatentActionEncoder::load(path.string());
  EXPECT_EQ(enc.hash(), hash);
  EXPECT_EQ(hash.size(), 16u);
  EXPECT_EQ(enc.metadata().at("run"), "test");
  EXPECT_EQ(enc.config(), micro_lam());
  EXPECT_EQ(enc.gfm_config(), micro_gfm());
  LamBatch<float> batch = make_batch(3, 21);
  Tensor<float> code = enc.encode(batch.image_t, batch.image_tk);
  EXPECT_EQ(code.shape(), strata::Shape({3, 4, 8}));
  EXPECT_TRUE(bitwise_equal(code, m.lam->encode(batch.image_t, batch.image_tk)));

  // the file holds the encoder and nothing else
  strata::io::SafetensorsFile file(path.string());
  for (const auto& k : file.keys()) {
    EXPECT_TRUE(k.rfind("gfm.", 0) == 0 || k.rfind("lam.", 0) == 0) << k;
    EXPECT_EQ(k.find("fdm."), std::string::npos) << k;
    EXPECT_EQ(k.find("geo."), std::string::npos) << k;
    EXPECT_EQ(k.find("lift"), std::string::npos) << k;
    EXPECT_EQ(k.find("decoder"), std::string::npos) << k;
    EXPECT_EQ(k.find("deep"), std::string::npos) << k;
  }
  EXPECT_TRUE(file.contains("gfm.levels.1.blocks.0.attn.qkv.weight"));
  EXPECT_TRUE(file.contains("lam.bottleneck.compress.weight"));
  EXPECT_TRUE(file.contains("lam.idm.queries"));
  fs::remove(path);
}

TEST(LatentActionEncoder, StrictLoadNamesWhatIsWrong) {
  auto m = make_micro();
  const fs::path good = lam_temp_path("good.safetensors"), bad = lam_temp_path("bad.safetensors");
  save_latent_action_encoder(good.string(), *m.lam);
  auto load_error = [&](const fs::path& p) { return error_of([&] { LatentActionEncoder::load(p.string()); }); };
  strata::io::SafetensorsFile file(good.string());
  auto rewrite = [&](std::vector<strata::io::TensorEntry> entries, strata::io::Metadata meta) {
    strata::io::save_safetensors(bad.string(), entries, meta);
  };

  // one flipped bit in the data: caught by the file's checksum, and, in a
  // file written without checksums, by the encoder's content hash
  {
    std::ifstream in(good, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    bytes[bytes.size() - 3] = static_cast<char>(bytes[bytes.size() - 3] ^ 0x10);
    std::ofstream(bad, std::ios::binary) << bytes;
    EXPECT_NE(load_error(bad).find("does not match its checksum"), std::string::npos) << load_error(bad);
    const auto flipped = strata::io::SafetensorsFile::from_bytes(bytes, "flipped", {.verify = false});
    strata::io::save_safetensors(bad.string(), flipped.entries(), flipped.metadata(), {.checksums = false});
    EXPECT_NE(load_error(bad).find("content hash mismatch"), std::string::npos) << load_error(bad);
    bytes.resize(bytes.size() / 2);  // truncated
    std::ofstream(bad, std::ios::binary | std::ios::trunc) << bytes;
    EXPECT_FALSE(load_error(bad).empty());
  }
  auto entries = file.entries();
  // a missing tensor
  {
    std::vector<strata::io::TensorEntry> fewer;
    for (const auto& e : entries)
      if (e.name != "lam.idm.phi.weight") fewer.push_back(e);
    rewrite(fewer, file.metadata());
    EXPECT_NE(load_error(bad).find("missing tensor 'lam.idm.phi.weight'"), std::string::npos) << load_error(bad);
  }
  // an extra tensor
  {
    auto more = entries;
    more.push_back(strata::io::TensorEntry::from("lam.fdm.norm.weight", strata::ones<float>({16})));
    rewrite(more, file.metadata());
    EXPECT_NE(load_error(bad).find("unexpected tensor 'lam.fdm.norm.weight'"), std::string::npos) << load_error(bad);
  }
  // a config that does not match the tensors
  {
    auto meta = file.metadata();
    LamConfig wider = micro_lam();
    wider.width = 32;
    meta["lam_config"] = nlohmann::json(wider).dump();
    rewrite(entries, meta);
    EXPECT_NE(load_error(bad).find("has shape"), std::string::npos) << load_error(bad);
    meta["lam_config"] = "{not json";
    rewrite(entries, meta);
    EXPECT_NE(load_error(bad).find("'lam_config' metadata is not valid JSON"), std::string::npos);
  }
  // another kind of file
  {
    auto meta = file.metadata();
    meta["format"] = "geolam-gfm";
    rewrite(entries, meta);
    EXPECT_NE(load_error(bad).find("format is 'geolam-gfm'"), std::string::npos) << load_error(bad);
    meta.erase("format");
    rewrite(entries, meta);
    EXPECT_NE(load_error(bad).find("no 'format' metadata"), std::string::npos) << load_error(bad);
  }
  EXPECT_FALSE(load_error(lam_temp_path("does-not-exist.safetensors")).empty());
  EXPECT_TRUE(load_error(good).empty());
  fs::remove(good);
  fs::remove(bad);
}

TEST(LamEval, GeoFloorAndPerChannelLossesAgreeWithTheTrainingLoss) {
  Micro<double> m = make_micro<double>();
  LamBatch<double> batch = make_batch<double>(3);
  const geolam::LamEval e = geolam::evaluate_lam(*m.lam, batch);
  ASSERT_EQ(e.geo_channels.size(), 7u);
  // L_geo is the mean of its channels: each channel's masked MSE over the same valid regions.
  double mean = 0;
  for (double c : e.geo_channels) mean += c / 7.0;
  EXPECT_NEAR(mean, e.geo, 1e-12);
  // The mean predictor's L_geo is the mean square of the valid targets, by hand.
  const std::vector<double> t = batch.tokens.to_vector(), v = batch.valid.to_vector();
  double ss = 0;
  int64_t valid = 0;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (v[i] == 0) continue;
    ++valid;
    for (int c = 0; c < 7; ++c) ss += t[i * 7 + c] * t[i * 7 + c];
  }
  EXPECT_NEAR(e.geo_mean, ss / static_cast<double>(valid * 7), 1e-12);
  // Channel 2 alone, by hand from the prediction.
  const Tensor<double> m_hat = m.lam->predict_geometry(m.lam->lift(m.lam->encode(batch.image_t, batch.image_tk)));
  const std::vector<double> p = m_hat.contiguous().to_vector();
  double c2 = 0;
  for (std::size_t i = 0; i < v.size(); ++i)
    if (v[i] != 0) c2 += (p[i * 7 + 2] - t[i * 7 + 2]) * (p[i * 7 + 2] - t[i * 7 + 2]);
  EXPECT_NEAR(e.geo_channels[2], c2 / static_cast<double>(valid), 1e-12);
  // Without tokens there is nothing to report.
  LamBatch<double> bare = batch;
  bare.tokens = {};
  bare.valid = {};
  const geolam::LamEval none = geolam::evaluate_lam(*m.lam, bare);
  EXPECT_TRUE(std::isnan(none.geo_mean));
  EXPECT_TRUE(none.geo_channels.empty());
}
