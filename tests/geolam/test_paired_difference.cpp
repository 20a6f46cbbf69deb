// Paired per-seed differences between ablation rows (probe/paired_difference.hpp).
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "geolam/probe/paired_difference.hpp"

namespace {

using geolam::PairedDifference;
using geolam::ProbeResults;
using geolam::ResultRow;

ProbeResults run(uint64_t seed, double robot_mse, double human_mse) {
  ProbeResults r;
  r.seed = seed;
  r.robot_mse = robot_mse;
  r.human_mse = human_mse;
  return r;
}

}  // namespace

TEST(StudentT, QuantilesMatchClosedFormsAndTheNormalLimit) {
  constexpr double pi = 3.14159265358979323846;
  // df = 1 is the Cauchy distribution: tan(pi (p - 1/2)).
  EXPECT_NEAR(geolam::student_t_quantile(0.975, 1), std::tan(pi * 0.475), 1e-9);
  // df = 2: (2p - 1) / sqrt(2 p (1 - p)).
  EXPECT_NEAR(geolam::student_t_quantile(0.975, 2), 0.95 / std::sqrt(2 * 0.975 * 0.025), 1e-9);
  EXPECT_NEAR(geolam::student_t_quantile(0.9, 2), 0.8 / std::sqrt(2 * 0.9 * 0.1), 1e-9);
  // Tabulated: t_{0.975, 4} = 2.776445, t_{0.975, 9} = 2.262157.
  EXPECT_NEAR(geolam::student_t_quantile(0.975, 4), 2.776445, 1e-6);
  EXPECT_NEAR(geolam::student_t_quantile(0.975, 9), 2.262157, 1e-6);
  // Many degrees of freedom: the normal quantile 1.959964.
  EXPECT_NEAR(geolam::student_t_quantile(0.975, 100000), 1.959964, 1e-4);
  EXPECT_DOUBLE_EQ(geolam::student_t_quantile(0.025, 4), -geolam::student_t_quantile(0.975, 4));
  EXPECT_THROW(geolam::student_t_quantile(1.0, 4), std::invalid_argument);
  EXPECT_THROW(geolam::student_t_quantile(0.5, 0), std::invalid_argument);
}

TEST(PairedDifference, MeanAndTIntervalOfThePerSeedDifferences) {
  // d = {1, 2, 3}: mean 2, sd 1, n 3, half-width t_{0.975,2} / sqrt(3).
  const PairedDifference d = geolam::paired_difference({2, 4, 6}, {1, 2, 3});
  const double half = geolam::student_t_quantile(0.975, 2) / std::sqrt(3.0);
  EXPECT_EQ(d.pairs, 3);
  EXPECT_DOUBLE_EQ(d.mean, 2.0);
  EXPECT_NEAR(d.lo, 2.0 - half, 1e-12);
  EXPECT_NEAR(d.hi, 2.0 + half, 1e-12);
  EXPECT_FALSE(d.excludes_zero());  // [-0.48, 4.48]

  // A constant gap that the seeds move together: the rows' spreads are
  // large, the difference's is small, and pairing resolves it.
  const PairedDifference tight = geolam::paired_difference({1.10, 0.61, 0.90, 1.31}, {1.0, 0.5, 0.8, 1.2});
  EXPECT_NEAR(tight.mean, 0.105, 1e-12);
  EXPECT_TRUE(tight.excludes_zero());
  EXPECT_GT(tight.lo, 0.0);

  // A non-finite side drops its pair; one pair gives a mean but no interval.
  const PairedDifference one = geolam::paired_difference({1.0, std::nan("")}, {0.5, 0.2});
  EXPECT_EQ(one.pairs, 1);
  EXPECT_DOUBLE_EQ(one.mean, 0.5);
  EXPECT_TRUE(std::isnan(one.lo));
  EXPECT_FALSE(one.excludes_zero());
  EXPECT_THROW(geolam::paired_difference({1.0}, {1.0, 2.0}), std::invalid_argument);
}

TEST(PairedDifference, RowsPairBySeedAndTheTableMarksIntervalsThatExcludeZero) {
  // Row A's runs in another order than B's, and a seed B lacks: pairs are (1, 1), (2, 2), (3, 3).
  const ResultRow a{"A", {run(3, 0.30, 1.0), run(1, 0.10, 0.7), run(2, 0.21, 1.3), run(9, 5.0, 5.0)}};
  const ResultRow b{"B", {run(1, 0.20, 0.9), run(2, 0.30, 0.8), run(3, 0.41, 1.2)}};
  const nlohmann::json j = geolam::paired_to_json({a, b}, {{"A", "B"}, {"A", "missing"}});
  ASSERT_EQ(j.size(), 1u);  // the comparison with a missing row is left out
  const nlohmann::json& robot = j[0]["Robot MSE"];
  EXPECT_EQ(robot["pairs"].get<int>(), 3);
  EXPECT_NEAR(robot["mean"].get<double>(), (-0.10 - 0.09 - 0.11) / 3.0, 1e-12);
  EXPECT_TRUE(robot["excludes_zero"].get<bool>());
  const nlohmann::json& human = j[0]["Human MSE"];  // differences -0.2, +0.5, -0.2
  EXPECT_FALSE(human["excludes_zero"].get<bool>());

  const std::string md = geolam::markdown_paired({a, b}, {{"A", "B"}});
  EXPECT_NE(md.find("| A − B |"), std::string::npos) << md;
  // Robot: excludes zero, marked; human: not marked.
  const std::size_t row = md.find("| A − B |");
  const std::string line = md.substr(row, md.find('\n', row) - row);
  const std::size_t robot_cell = line.find('|', 2), human_cell = line.find('|', robot_cell + 1);
  EXPECT_NE(line.substr(robot_cell, human_cell - robot_cell).find('*'), std::string::npos) << line;
  const std::size_t next = line.find('|', human_cell + 1);
  EXPECT_EQ(line.substr(human_cell, next - human_cell).find('*'), std::string::npos) << line;
}
