// The scoped profiler: per-op forward/backward calls and time, allocator
// peak, and nothing recorded when it is off.
#include <gtest/gtest.h>

#include <sstream>
#include <strata/strata.hpp>

using namespace strata;

namespace {
const profiler::Entry* find(const std::vector<profiler::Entry>& es, const std::string& name, profiler::Phase ph) {
  for (const auto& e : es)
    if (e.name == name && e.phase == ph) return &e;
  return nullptr;
}
}  // namespace

TEST(Profiler, CountsForwardAndBackwardPerOp) {
  auto x = ones<float>({64, 64}).requires_grad_();
  std::vector<profiler::Entry> es;
  {
    profiler::Session session;
    for (int i = 0; i < 3; ++i) {
      auto y = sum(exp(x) * x);
      y.backward();
    }
    es = profiler::entries();
  }
  const auto* fexp = find(es, "exp", profiler::Phase::forward);
  ASSERT_NE(fexp, nullptr);
  EXPECT_GE(fexp->calls, 3);  // 3 forwards (+ the exp recomputed inside exp's backward)
  const auto* bexp = find(es, "exp backward", profiler::Phase::backward);
  ASSERT_NE(bexp, nullptr);
  EXPECT_EQ(bexp->calls, 3);
  const auto* bmul = find(es, "mul backward", profiler::Phase::backward);
  ASSERT_NE(bmul, nullptr);
  EXPECT_EQ(bmul->calls, 3);
  EXPECT_GE(bmul->total_ms, 0.0);
  std::ostringstream os;
  profiler::print(os);
  EXPECT_NE(os.str().find("exp backward"), std::string::npos);
  EXPECT_NE(os.str().find("allocator: peak"), std::string::npos);
}

TEST(Profiler, RecordsNothingWhenOff) {
  profiler::reset();
  auto x = ones<float>({8});
  (void)exp(x);
  EXPECT_TRUE(profiler::entries().empty());
  EXPECT_FALSE(profiler::enabled());
}

TEST(Profiler, ScopesCanNameModules) {
  profiler::Session session;
  {
    profiler::Scope s("encoder");
    (void)exp(ones<float>({4}));
  }
  auto es = profiler::entries();
  const auto* e = find(es, "encoder", profiler::Phase::forward);
  ASSERT_NE(e, nullptr);
  EXPECT_EQ(e->calls, 1);
}
