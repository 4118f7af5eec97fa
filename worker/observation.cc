#include "worker/observation.h"

#include <algorithm>
#include <cmath>

#include "common/status.h"

namespace mtc::worker {
namespace {

constexpr double kDegToRad = 3.14159265358979323846 / 180.0;

// Cell keys order cells by column (cx), then row (cy), so that the cells of
// one column between two rows are one contiguous run of the sorted keys.
int64_t CellKey(int64_t cx, int64_t cy) { return cx * (int64_t{1} << 32) + (cy + (1 << 30)); }

float Clip(double v) { return static_cast<float>(std::clamp(v, -1.0, 1.0)); }

// Grid cell edge (m). Smaller cells scan fewer vehicles outside the region
// but need more lookups; a tenth of the 70 m x 10 m region's length is a
// good balance (measured with bench_worker).
constexpr double kCellM = 10.0;

}  // namespace

ObservationBuilder::ObservationBuilder(ObservationConfig config) : config_(config) {}

void ObservationBuilder::Build(const std::vector<Kinematics>& all, const std::vector<int>& egos,
                               Eigen::MatrixXf* out) {
  MTC_CHECK(config_.max_speed > 0, "ObservationConfig.max_speed must be positive");
  const int dim = config_.dim();
  out->resize(dim, static_cast<Eigen::Index>(egos.size()));
  const size_t n = all.size();
  const double inv_cell = 1.0 / kCellM;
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
    const auto cx = static_cast<int64_t>(std::floor(all[i].x * inv_cell));
    const auto cy = static_cast<int64_t>(std::floor(all[i].y * inv_cell));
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
  // Nearest first; equal distances in SUMO's vehicle order.
  auto by_dist = [](const Candidate& a, const Candidate& b) {
    return a.dist2 < b.dist2 || (a.dist2 == b.dist2 && a.id < b.id);
  };
  auto nearest = [&by_dist](std::vector<Candidate>* c, int k) {
    if (static_cast<int>(c->size()) > k) {
      std::partial_sort(c->begin(), c->begin() + k, c->end(), by_dist);
      c->resize(k);
    } else {
      std::sort(c->begin(), c->end(), by_dist);
    }
  };
  for (size_t j = 0; j < egos.size(); ++j) {
    const int e = egos[j];
    const double ex = all[e].x, ey = all[e].y;
    const double fx = fx_[e], fy = fy_[e];  // forward
    const double rx = fy, ry = -fx;         // right
    const double evx = vx_[e], evy = vy_[e];
    front_.clear();
    rear_.clear();
    // Bounding box of the region (ego frame [-lat_max, lat_max] x [-rear,
    // front]) in network coordinates, widened by a millimetre for rounding.
    constexpr double kEps = 1e-3;
    const double x_lo = ex + std::min(-rear * fx, front * fx) - lat_max * std::abs(rx) - kEps;
    const double x_hi = ex + std::max(-rear * fx, front * fx) + lat_max * std::abs(rx) + kEps;
    const double y_lo = ey + std::min(-rear * fy, front * fy) - lat_max * std::abs(ry) - kEps;
    const double y_hi = ey + std::max(-rear * fy, front * fy) + lat_max * std::abs(ry) + kEps;
    const auto cx_lo = static_cast<int64_t>(std::floor(x_lo * inv_cell));
    const auto cx_hi = static_cast<int64_t>(std::floor(x_hi * inv_cell));
    const auto cy_lo = static_cast<int64_t>(std::floor(y_lo * inv_cell));
    const auto cy_hi = static_cast<int64_t>(std::floor(y_hi * inv_cell));
    for (int64_t cx = cx_lo; cx <= cx_hi; ++cx) {
      const int64_t first = CellKey(cx, cy_lo), last = CellKey(cx, cy_hi);
      size_t k =
          static_cast<size_t>(std::lower_bound(keys_.begin(), keys_.end(), first) - keys_.begin());
      for (; k < n && keys_[k] <= last; ++k) {
        const double px = sx_[k] - ex, py = sy_[k] - ey;
        const double lat = px * rx + py * ry;
        if (lat > lat_max || lat < -lat_max) continue;
        const double lon = px * fx + py * fy;
        if (lon > front || lon < -rear || sid_[k] == e) continue;
        const double rvx = svx_[k] - evx, rvy = svy_[k] - evy;
        Candidate c{px * px + py * py, sid_[k], lat, lon, rvx * rx + rvy * ry, rvx * fx + rvy * fy};
        (lon >= 0 ? front_ : rear_).push_back(c);
      }
    }
    nearest(&front_, config_.front_slots);
    nearest(&rear_, config_.rear_slots);
    float* col = out->col(static_cast<Eigen::Index>(j)).data();
    auto fill = [&col, inv_lat, inv_v](const std::vector<Candidate>& c, int slots, double inv_lon,
                                       float pad) {
      for (int s = 0; s < slots; ++s) {
        if (s < static_cast<int>(c.size())) {
          col[0] = Clip(c[s].lat * inv_lat);
          col[1] = Clip(c[s].lon * inv_lon);
          col[2] = Clip(c[s].vlat * inv_v);
          col[3] = Clip(c[s].vlon * inv_v);
        } else {
          col[0] = col[1] = col[2] = col[3] = pad;
        }
        col += 4;
      }
    };
    fill(front_, config_.front_slots, inv_front, 1.0f);
    fill(rear_, config_.rear_slots, inv_rear, -1.0f);
  }
}

}  // namespace mtc::worker
