// nn::Module: registry, dotted names, modes, freezing, state_dict.
#include <gtest/gtest.h>

#include <strata/nn/linear.hpp>
#include <strata/strata.hpp>

using namespace strata;

namespace {
struct Block : nn::Module<double> {
  std::shared_ptr<nn::Linear<double>> fc1, fc2;
  Tensor<double> running;
  explicit Block(Generator& g) {
    fc1 = register_module("fc1", std::make_shared<nn::Linear<double>>(3, 4, g));
    fc2 = register_module("fc2", std::make_shared<nn::Linear<double>>(4, 2, g, false));
    running = register_buffer("running", zeros<double>({2}));
  }
  Tensor<double> forward(const Tensor<double>& x) const { return fc2->forward(tanh(fc1->forward(x))); }
};
struct Net : nn::Module<double> {
  std::shared_ptr<nn::ModuleList<Block, double>> blocks;
  explicit Net(Generator& g) {
    blocks = register_module("blocks", std::make_shared<nn::ModuleList<Block, double>>());
    blocks->push_back(std::make_shared<Block>(g));
    blocks->push_back(std::make_shared<Block>(g));
  }
};
}  // namespace

TEST(Module, DottedNamesInRegistrationOrder) {
  Generator g(0);
  Net net(g);
  std::vector<std::string> names;
  for (auto& [n, p] : net.named_parameters()) names.push_back(n);
  EXPECT_EQ(names, (std::vector<std::string>{"blocks.0.fc1.weight", "blocks.0.fc1.bias", "blocks.0.fc2.weight",
                                             "blocks.1.fc1.weight", "blocks.1.fc1.bias", "blocks.1.fc2.weight"}));
  EXPECT_EQ(net.num_parameters(), 2 * (12 + 4 + 8));
  auto sd = net.state_dict();
  EXPECT_EQ(sd.size(), 8u);
  EXPECT_EQ(sd.back().first, "blocks.1.running");
}

TEST(Module, RejectsBadNames) {
  Generator g(0);
  Block b(g);
  EXPECT_THROW(b.register_parameter("fc1", zeros<double>({1})), ValueError);
  EXPECT_THROW(b.register_parameter("a.b", zeros<double>({1})), ValueError);
}

TEST(Module, TrainEvalPropagates) {
  Generator g(0);
  Net net(g);
  net.eval();
  EXPECT_FALSE((*net.blocks)[1]->fc1->is_training());
  net.train();
  EXPECT_TRUE((*net.blocks)[1]->fc1->is_training());
}

TEST(Module, FrozenTakesNoGradientButPassesItThrough) {
  Generator g(1);
  Block b(g);
  b.freeze();
  auto x = randn<double>({5, 3}, g).requires_grad_();
  sum(b.forward(x)).backward();
  for (auto& p : b.parameters()) EXPECT_FALSE(p.grad().defined());
  ASSERT_TRUE(x.grad().defined());
  EXPECT_GT(sum(abs(x.grad())).item(), 0.0);
  b.unfreeze();
  sum(b.forward(x)).backward();
  for (auto& p : b.parameters()) EXPECT_TRUE(p.grad().defined());
}

TEST(Module, StateDictRoundTripAndErrors) {
  Generator g1(1), g2(2);
  Block a(g1), b(g2);
  auto x = randn<double>({2, 3}, g1);
  EXPECT_NE(sum(a.forward(x)).item(), sum(b.forward(x)).item());
  Tensor<double> handle = b.fc1->weight;
  b.load_state_dict(a.state_dict());
  EXPECT_EQ(a.forward(x).to_vector(), b.forward(x).to_vector());
  EXPECT_EQ(handle.storage(), b.fc1->weight.storage());  // copied in place
  auto sd = a.state_dict();
  sd[0].second = zeros<double>({9, 9});
  try {
    b.load_state_dict(sd);
    FAIL();
  } catch (const ShapeError& e) {
    EXPECT_NE(std::string(e.what()).find("fc1.weight"), std::string::npos);
  }
  sd = a.state_dict();
  sd.pop_back();
  EXPECT_THROW(b.load_state_dict(sd), ValueError);
  EXPECT_NO_THROW(b.load_state_dict(sd, false));
  sd = a.state_dict();
  sd.emplace_back("extra", zeros<double>({1}));
  EXPECT_THROW(b.load_state_dict(sd), ValueError);
}

TEST(Module, LinearMatchesFormulaAndGradcheck) {
  Generator g(3);
  nn::Linear<double> fc(3, 2, g);
  auto x = randn<double>({4, 3}, g);
  auto y = fc(x);
  for (int i = 0; i < 4; ++i)
    for (int o = 0; o < 2; ++o) {
      double ref = fc.bias(o);
      for (int k = 0; k < 3; ++k) ref += x(i, k) * fc.weight(o, k);
      EXPECT_NEAR(y(i, o), ref, 1e-12);
    }
  // init bounds: U(-1/sqrt(in), 1/sqrt(in))
  EXPECT_LE(max(abs(fc.weight)).item(), 1 / std::sqrt(3.0));
  auto r = gradcheck([&](const std::vector<Tensor<double>>& in) { return linear(in[0], in[1], in[2]); },
                     {x, fc.weight.detach(), fc.bias.detach()});
  EXPECT_TRUE(r) << r;
}

TEST(Module, SameSeedSameModule) {
  Generator g1(7), g2(7);
  Block a(g1), b(g2);
  auto sa = a.state_dict(), sb = b.state_dict();
  for (std::size_t i = 0; i < sa.size(); ++i) EXPECT_EQ(sa[i].second.to_vector(), sb[i].second.to_vector());
}

TEST(Init, XavierAndTruncNormal) {
  Generator g(4);
  auto w = nn::init::xavier_uniform<double>({200, 300}, g);
  double a = std::sqrt(6.0 / 500);
  EXPECT_LE(max(abs(w)).item(), a);
  EXPECT_NEAR(var(w).item(), a * a / 3, 0.05 * a * a / 3);
  auto t = nn::init::trunc_normal<double>({100000}, g, 0.0, 1.0, -2.0, 2.0);
  EXPECT_LE(max(t).item(), 2.0);
  EXPECT_GE(min(t).item(), -2.0);
  EXPECT_NEAR(mean(t).item(), 0.0, 0.02);
  EXPECT_NEAR(var(t).item(), 0.7737, 0.02);  // variance of N(0,1) truncated to [-2, 2]
}
