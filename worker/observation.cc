#include "worker/observation.h"

#include <algorithm>
#include <cmath>

#include "common/status.h"

namespace mtc::worker {
namespace {

constexpr double kDegToRad = 3.14159265358979323846 / 180.0;

int64_t CellKey(int64_t cx, int64_t cy) { return (cx << 32) ^ (cy & 0xffffffff); }

float Clip(double v) { return static_cast<float>(std::clamp(v, -1.0, 1.0)); }

}  // namespace

ObservationBuilder::ObservationBuilder(ObservationConfig config) : config_(config) {
  const double reach = std::max(config_.front_m, config_.rear_m);
  // Any observable vehicle lies within this distance of the ego.
  cell_m_ = std::max(1.0, std::hypot(reach, config_.lateral_m));
}

void ObservationBuilder::Build(const std::vector<Kinematics>& all, const std::vector<int>& egos,
                               Eigen::MatrixXf* out) {
  MTC_CHECK(config_.max_speed > 0, "ObservationConfig.max_speed must be positive");
  const int dim = config_.dim();
  out->resize(dim, static_cast<Eigen::Index>(egos.size()));
  const size_t n = all.size();
  vx_.resize(n);
  vy_.resize(n);
  fx_.resize(n);
  fy_.resize(n);
  cells_.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const double a = all[i].angle_deg * kDegToRad;
    fx_[i] = std::sin(a);
    fy_[i] = std::cos(a);
    vx_[i] = all[i].speed * fx_[i];
    vy_[i] = all[i].speed * fy_[i];
    const auto cx = static_cast<int64_t>(std::floor(all[i].x / cell_m_));
    const auto cy = static_cast<int64_t>(std::floor(all[i].y / cell_m_));
    cells_[i] = {CellKey(cx, cy), static_cast<int>(i)};
  }
  std::sort(cells_.begin(), cells_.end());
  keys_.resize(n);
  sx_.resize(n);
  sy_.resize(n);
  svx_.resize(n);
  svy_.resize(n);
  sid_.resize(n);
  for (size_t k = 0; k < n; ++k) {
    const int i = cells_[k].second;
    keys_[k] = cells_[k].first;
    sx_[k] = all[i].x;
    sy_[k] = all[i].y;
    svx_[k] = vx_[i];
    svy_[k] = vy_[i];
    sid_[k] = i;
  }

  const double lat_max = config_.lateral_m, front = config_.front_m, rear = config_.rear_m;
  const double inv_lat = 1.0 / lat_max, inv_front = 1.0 / front;
  const double inv_rear = 1.0 / rear, inv_v = 1.0 / config_.max_speed;
  for (size_t j = 0; j < egos.size(); ++j) {
    const int e = egos[j];
    const double ex = all[e].x, ey = all[e].y;
    const double fx = fx_[e], fy = fy_[e];  // forward
    const double rx = fy, ry = -fx;         // right
    const double evx = vx_[e], evy = vy_[e];
    front_.clear();
    rear_.clear();
    const auto ecx = static_cast<int64_t>(std::floor(ex / cell_m_));
    const auto ecy = static_cast<int64_t>(std::floor(ey / cell_m_));
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const int64_t key = CellKey(ecx + dx, ecy + dy);
        size_t k =
            static_cast<size_t>(std::lower_bound(keys_.begin(), keys_.end(), key) - keys_.begin());
        for (; k < n && keys_[k] == key; ++k) {
          const double px = sx_[k] - ex, py = sy_[k] - ey;
          const double lat = px * rx + py * ry;
          if (lat > lat_max || lat < -lat_max) continue;
          const double lon = px * fx + py * fy;
          if (lon > front || lon < -rear || sid_[k] == e) continue;
          const double rvx = svx_[k] - evx, rvy = svy_[k] - evy;
          const double vlon = rvx * fx + rvy * fy;
          const double vlat = rvx * rx + rvy * ry;
          const auto d2 = static_cast<float>(px * px + py * py);
          if (lon >= 0) {
            front_.push_back({d2, Clip(lat * inv_lat), Clip(lon * inv_front), Clip(vlat * inv_v),
                              Clip(vlon * inv_v)});
          } else {
            rear_.push_back({d2, Clip(lat * inv_lat), Clip(lon * inv_rear), Clip(vlat * inv_v),
                             Clip(vlon * inv_v)});
          }
        }
      }
    }
    auto nearest = [](std::vector<Candidate>* c, int k) {
      auto by_dist = [](const Candidate& a, const Candidate& b) { return a.dist2 < b.dist2; };
      if (static_cast<int>(c->size()) > k) {
        std::partial_sort(c->begin(), c->begin() + k, c->end(), by_dist);
        c->resize(k);
      } else {
        std::sort(c->begin(), c->end(), by_dist);
      }
    };
    nearest(&front_, config_.front_slots);
    nearest(&rear_, config_.rear_slots);
    float* col = out->col(static_cast<Eigen::Index>(j)).data();
    auto fill = [&col](const std::vector<Candidate>& c, int slots, float pad) {
      for (int s = 0; s < slots; ++s) {
        if (s < static_cast<int>(c.size())) {
          col[0] = c[s].x;
          col[1] = c[s].y;
          col[2] = c[s].vx;
          col[3] = c[s].vy;
        } else {
          col[0] = col[1] = col[2] = col[3] = pad;
        }
        col += 4;
      }
    };
    fill(front_, config_.front_slots, 1.0f);
    fill(rear_, config_.rear_slots, -1.0f);
  }
}

}  // namespace mtc::worker
