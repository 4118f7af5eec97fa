#include "worker/observation.h"

#include <gtest/gtest.h>

#include <cmath>

namespace mtc::worker {
namespace {

ObservationConfig Cfg() {
  ObservationConfig c;
  c.max_speed = 20.0;
  return c;
}

// Places `other` at (forward, right) metres from an ego at (x0, y0) heading
// `angle` (SUMO degrees), i.e. in the ego frame.
Kinematics At(const Kinematics& ego, double forward, double right, double speed = 0,
              double angle = -1) {
  const double a = ego.angle_deg * M_PI / 180.0;
  const double fx = std::sin(a), fy = std::cos(a), rx = fy, ry = -fx;
  Kinematics k;
  k.x = ego.x + forward * fx + right * rx;
  k.y = ego.y + forward * fy + right * ry;
  k.angle_deg = angle < 0 ? ego.angle_deg : angle;
  k.speed = speed;
  return k;
}

Eigen::MatrixXf Build(const std::vector<Kinematics>& all, std::vector<int> egos = {0}) {
  ObservationBuilder b(Cfg());
  Eigen::MatrixXf out;
  b.Build(all, egos, &out);
  return out;
}

// Slot s of column 0: front slots 0..9, rear slots 10..14.
Eigen::Vector4f Slot(const Eigen::MatrixXf& o, int s, int col = 0) {
  return o.block<4, 1>(4 * s, col);
}

TEST(ObservationTest, EmptySurroundingsArePadded) {
  Kinematics ego{100, 100, 0, 10};
  auto o = Build({ego});
  ASSERT_EQ(o.rows(), 60);
  ASSERT_EQ(o.cols(), 1);
  for (int s = 0; s < 10; ++s) EXPECT_EQ(Slot(o, s), Eigen::Vector4f(1, 1, 1, 1)) << s;
  for (int s = 10; s < 15; ++s) EXPECT_EQ(Slot(o, s), Eigen::Vector4f(-1, -1, -1, -1)) << s;
}

TEST(ObservationTest, AheadBehindAndOutsideTheBand) {
  Kinematics ego{0, 0, 0, 10};
  std::vector<Kinematics> all = {ego,
                                 At(ego, 25, 2.5),    // front, right of ego
                                 At(ego, -10, -2.5),  // rear, left
                                 At(ego, 30, 5.5),    // outside lateral band
                                 At(ego, 51, 0),      // beyond d_f
                                 At(ego, -21, 0)};    // beyond d_b
  auto o = Build(all);
  // (x lateral / 5, y forward / 50), relative velocity (-10 along y) / 20.
  EXPECT_NEAR(o(0, 0), 0.5, 1e-5);
  EXPECT_NEAR(o(1, 0), 0.5, 1e-5);
  EXPECT_NEAR(o(2, 0), 0.0, 1e-5);
  EXPECT_NEAR(o(3, 0), -0.5, 1e-5);
  EXPECT_EQ(Slot(o, 1), Eigen::Vector4f(1, 1, 1, 1));
  EXPECT_NEAR(o(40, 0), -0.5, 1e-5);        // rear x
  EXPECT_NEAR(o(41, 0), -10.0 / 20, 1e-5);  // rear y / d_b
  EXPECT_EQ(Slot(o, 11), Eigen::Vector4f(-1, -1, -1, -1));
}

TEST(ObservationTest, BoundariesAreInclusive) {
  Kinematics ego{0, 0, 0, 0};
  auto o = Build({ego, At(ego, 50, 5), At(ego, -20, -5)});
  EXPECT_NEAR(o(0, 0), 1.0, 1e-5);
  EXPECT_NEAR(o(1, 0), 1.0, 1e-5);
  EXPECT_NEAR(o(40, 0), -1.0, 1e-5);
  EXPECT_NEAR(o(41, 0), -1.0, 1e-5);
  // Just beyond: padded.
  auto o2 = Build({ego, At(ego, 50.2, 0), At(ego, 0, 5.2)});
  EXPECT_EQ(Slot(o2, 0), Eigen::Vector4f(1, 1, 1, 1));
  EXPECT_EQ(Slot(o2, 10), Eigen::Vector4f(-1, -1, -1, -1));
}

TEST(ObservationTest, NearestFirstAndTruncatedAt10And5) {
  Kinematics ego{-3, 7, 0, 0};
  std::vector<Kinematics> all = {ego};
  // 14 ahead at 3, 6, ..., 42 m (shuffled), 8 behind at 2, 4, ..., 16 m.
  for (int k : {7, 3, 12, 1, 14, 9, 2, 11, 5, 13, 4, 10, 8, 6}) all.push_back(At(ego, 3.0 * k, 0));
  for (int k : {5, 2, 8, 1, 7, 3, 6, 4}) all.push_back(At(ego, -2.0 * k, 0));
  auto o = Build(all);
  for (int s = 0; s < 10; ++s) EXPECT_NEAR(o(4 * s + 1, 0), 3.0 * (s + 1) / 50, 1e-5) << s;
  for (int s = 0; s < 5; ++s) EXPECT_NEAR(o(40 + 4 * s + 1, 0), -2.0 * (s + 1) / 20, 1e-5) << s;
}

TEST(ObservationTest, RotationIntoEgoFrameForSeveralHeadings) {
  for (double heading : {0.0, 45.0, 90.0, 135.0, 180.0, 270.0, 333.0}) {
    Kinematics ego{500, -200, heading, 10};
    // Other: 20 m ahead, 3 m to the right, driving 90° clockwise of the ego at 10 m/s.
    auto o = Build({ego, At(ego, 20, 3, 10, std::fmod(heading + 90, 360))});
    EXPECT_NEAR(o(0, 0), 3.0 / 5, 1e-4) << heading;
    EXPECT_NEAR(o(1, 0), 20.0 / 50, 1e-4) << heading;
    // Relative velocity in ego frame: other moves right at 10 (x=+10), ego forward 10 (y=-10).
    EXPECT_NEAR(o(2, 0), 10.0 / 20, 1e-4) << heading;
    EXPECT_NEAR(o(3, 0), -10.0 / 20, 1e-4) << heading;
  }
}

TEST(ObservationTest, NorthHeadingMeansRightIsEast) {
  Kinematics ego{0, 0, 0, 0};     // facing north (+y)
  Kinematics other{2, 10, 0, 0};  // 10 m north, 2 m east
  auto o = Build({ego, other});
  EXPECT_NEAR(o(0, 0), 2.0 / 5, 1e-5);
  EXPECT_NEAR(o(1, 0), 10.0 / 50, 1e-5);
  Kinematics ego_east{0, 0, 90, 0};  // facing east: north is to its left
  auto o2 = Build({ego_east, Kinematics{10, 2, 90, 0}});
  EXPECT_NEAR(o2(0, 0), -2.0 / 5, 1e-5);
  EXPECT_NEAR(o2(1, 0), 10.0 / 50, 1e-5);
}

TEST(ObservationTest, VelocityNormalizedAndClipped) {
  Kinematics ego{0, 0, 0, 0};
  // Oncoming at 30 m/s: relative -30 along y, clipped to -1; a follower faster by 5 m/s.
  auto o = Build({ego, At(ego, 40, 0, 30, 180), At(ego, -5, 0, 5)});
  EXPECT_NEAR(o(3, 0), -1.0, 1e-6);
  EXPECT_NEAR(o(43, 0), 5.0 / 20, 1e-5);
  for (int r = 0; r < 60; ++r) {
    EXPECT_LE(o(r, 0), 1.0f);
    EXPECT_GE(o(r, 0), -1.0f);
  }
}

TEST(ObservationTest, SeveralEgosAcrossGridCells) {
  // Egos at cell borders see neighbours in adjacent cells.
  std::vector<Kinematics> all;
  for (int i = 0; i < 40; ++i) all.push_back({i * 7.0 - 140, 49.0, 90, 5});
  Eigen::MatrixXf o;
  ObservationBuilder b(Cfg());
  std::vector<int> egos;
  for (int i = 0; i < 40; ++i) egos.push_back(i);
  b.Build(all, egos, &o);
  ASSERT_EQ(o.cols(), 40);
  for (int i = 0; i < 40; ++i) {
    const int ahead = std::min(10, std::min(39 - i, 7));  // within 50 m: 7 m spacing -> 7
    for (int s = 0; s < ahead; ++s) EXPECT_NEAR(o(4 * s + 1, i), 7.0 * (s + 1) / 50, 1e-4);
    if (ahead < 10) {
      EXPECT_EQ(Slot(o, ahead, i), Eigen::Vector4f(1, 1, 1, 1));
    }
    const int behind = std::min(i, 2);  // within 20 m: 7, 14
    for (int s = 0; s < behind; ++s) EXPECT_NEAR(o(40 + 4 * s + 1, i), -7.0 * (s + 1) / 20, 1e-4);
    EXPECT_EQ(Slot(o, 10 + behind, i), Eigen::Vector4f(-1, -1, -1, -1));
  }
}

}  // namespace
}  // namespace mtc::worker
