#include "worker/observation.h"

#include <algorithm>
#include <cmath>

#include "common/status.h"

namespace mtc::worker {
namespace {

constexpr double kDegToRad = 3.14159265358979323846 / 180.0;

float Clip(double v) { return static_cast<float>(std::clamp(v, -1.0, 1.0)); }

// Grid cell edge (m). Smaller cells scan fewer vehicles outside the region
// but need more lookups; a tenth of the 70 m x 10 m region's length is a
// good balance (measured with bench_worker).
constexpr double kCellM = 10.0;
// At most this many cells (the grid spans the vehicles' bounding box and is
// cleared every step); larger spreads get larger cells.
constexpr double kMaxCells = 16384;

}  // namespace

ObservationBuilder::ObservationBuilder(ObservationConfig config) : config_(config) {}

void ObservationBuilder::Grid::CellOf(double x, double y, int64_t* cx, int64_t* cy) const {
  *cx = static_cast<int64_t>(std::floor((x - min_x) * inv_cell));
  *cy = static_cast<int64_t>(std::floor((y - min_y) * inv_cell));
}

// A dense grid over the vehicles' bounding box, kCellM cells unless that
// would make more than kMaxCells.
ObservationBuilder::Grid ObservationBuilder::GridOver(const std::vector<Kinematics>& all) {
  const size_t n = all.size();
  double min_x = 0, min_y = 0, max_x = 0, max_y = 0;
  if (n > 0) {
    min_x = max_x = all[0].x;
    min_y = max_y = all[0].y;
  }
  for (size_t i = 1; i < n; ++i) {
    min_x = std::min(min_x, all[i].x);
    max_x = std::max(max_x, all[i].x);
    min_y = std::min(min_y, all[i].y);
    max_y = std::max(max_y, all[i].y);
  }
  double cell = kCellM;
  const double area_cells = (max_x - min_x + kCellM) * (max_y - min_y + kCellM) / (kCellM * kCellM);
  if (area_cells > kMaxCells) cell = kCellM * std::sqrt(area_cells / kMaxCells);
  Grid grid;
  grid.min_x = min_x;
  grid.min_y = min_y;
  grid.inv_cell = 1.0 / cell;
  if (n > 0) {
    grid.CellOf(max_x, max_y, &grid.nx, &grid.ny);
    ++grid.nx;
    ++grid.ny;
  }
  return grid;
}

// Headings and velocities of all vehicles, and the vehicles sorted by cell
// (column-major, cell = cx * ny + cy) by counting sort: the vehicles of one
// column between two rows are then one contiguous run of the sorted arrays,
// found without a search.
void ObservationBuilder::SortIntoGrid(const std::vector<Kinematics>& all, const Grid& grid) {
  const size_t n = all.size();
  const int64_t ny = grid.ny;
  vx_.resize(n);
  vy_.resize(n);
  fx_.resize(n);
  fy_.resize(n);
  cell_.resize(n);
  start_.assign(static_cast<size_t>(grid.nx * ny + 1), 0);
  for (size_t i = 0; i < n; ++i) {
    const double a = all[i].angle_deg * kDegToRad;
    fx_[i] = std::sin(a);
    fy_[i] = std::cos(a);
    vx_[i] = all[i].speed * fx_[i];
    vy_[i] = all[i].speed * fy_[i];
    int64_t cx, cy;
    grid.CellOf(all[i].x, all[i].y, &cx, &cy);
    cell_[i] = static_cast<int>(cx * ny + cy);
    ++start_[static_cast<size_t>(cell_[i]) + 1];
  }
  for (size_t c = 1; c < start_.size(); ++c) start_[c] += start_[c - 1];
  fill_.assign(start_.begin(), start_.end() - 1);
  sx_.resize(n);
  sy_.resize(n);
  svx_.resize(n);
  svy_.resize(n);
  sid_.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const int k = fill_[static_cast<size_t>(cell_[i])]++;
    sx_[k] = all[i].x;
    sy_[k] = all[i].y;
    svx_[k] = vx_[i];
    svy_[k] = vy_[i];
    sid_[k] = static_cast<int>(i);
  }
}

// Every other vehicle in ego e's front and rear regions into front_ and
// rear_ (unsorted), scanning only the cells under the regions' bounding box.
void ObservationBuilder::Gather(const std::vector<Kinematics>& all, const Grid& grid, int e) {
  const double lat_max = config_.lateral_m, front = config_.front_m, rear = config_.rear_m;
  const int64_t nx = grid.nx, ny = grid.ny;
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
  int64_t cx_lo, cy_lo, cx_hi, cy_hi;
  grid.CellOf(x_lo, y_lo, &cx_lo, &cy_lo);
  grid.CellOf(x_hi, y_hi, &cx_hi, &cy_hi);
  cx_lo = std::max<int64_t>(cx_lo, 0);
  cy_lo = std::max<int64_t>(cy_lo, 0);
  cx_hi = std::min<int64_t>(cx_hi, nx - 1);
  cy_hi = std::min<int64_t>(cy_hi, ny - 1);
  for (int64_t cx = cx_lo; cx <= cx_hi && cy_lo <= cy_hi; ++cx) {
    const int end = start_[static_cast<size_t>(cx * ny + cy_hi + 1)];
    for (int k = start_[static_cast<size_t>(cx * ny + cy_lo)]; k < end; ++k) {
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
}

// The k nearest of *c, nearest first; equal distances in SUMO's vehicle order.
void ObservationBuilder::Nearest(std::vector<Candidate>* c, int k) {
  auto by_dist = [](const Candidate& a, const Candidate& b) {
    return a.dist2 < b.dist2 || (a.dist2 == b.dist2 && a.id < b.id);
  };
  if (static_cast<int>(c->size()) > k) {
    std::partial_sort(c->begin(), c->begin() + k, c->end(), by_dist);
    c->resize(k);
  } else {
    std::sort(c->begin(), c->end(), by_dist);
  }
}

// Writes `slots` slots of 4 floats from col on (missing ones `pad`); returns
// the end of what it wrote.
float* ObservationBuilder::FillSlots(float* col, const std::vector<Candidate>& c, int slots,
                                     double inv_lat, double inv_lon, double inv_v, float pad) {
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
  return col;
}

void ObservationBuilder::Build(const std::vector<Kinematics>& all, const std::vector<int>& egos,
                               Eigen::MatrixXf* out) {
  MTC_CHECK(config_.max_speed > 0, "ObservationConfig.max_speed must be positive");
  const int dim = config_.dim();
  out->resize(dim, static_cast<Eigen::Index>(egos.size()));
  const Grid grid = GridOver(all);
  SortIntoGrid(all, grid);

  const double inv_lat = 1.0 / config_.lateral_m, inv_front = 1.0 / config_.front_m;
  const double inv_rear = 1.0 / config_.rear_m, inv_v = 1.0 / config_.max_speed;
  for (size_t j = 0; j < egos.size(); ++j) {
    Gather(all, grid, egos[j]);
    Nearest(&front_, config_.front_slots);
    Nearest(&rear_, config_.rear_slots);
    float* col = out->col(static_cast<Eigen::Index>(j)).data();
    col = FillSlots(col, front_, config_.front_slots, inv_lat, inv_front, inv_v, 1.0f);
    FillSlots(col, rear_, config_.rear_slots, inv_lat, inv_rear, inv_v, -1.0f);
  }
}

}  // namespace mtc::worker

namespace mtc::worker {

void BuildConflictFeatures(const std::vector<Kinematics>& all, const std::vector<int>& egos,
                           const ConflictZone& zone, const ConflictConfig& config, int row0,
                           Eigen::MatrixXf* out, std::vector<float>* danger) {
  MTC_CHECK(zone.max_speed > 0 && zone.radius_m > 0 && config.radius_m > 0,
            "BuildConflictFeatures: zone radius, max_speed and radius_m must be positive");
  MTC_CHECK(out == nullptr || (out->rows() >= row0 + config.dim() &&
                               out->cols() == static_cast<Eigen::Index>(egos.size())),
            "BuildConflictFeatures: output too small");
  danger->assign(egos.size(), 0.0f);
  const size_t n = all.size();
  // Unit headings, once per vehicle.
  std::vector<double> hx(n), hy(n);
  for (size_t i = 0; i < n; ++i) {
    const double a = all[i].angle_deg * kDegToRad;
    hx[i] = std::sin(a);
    hy[i] = std::cos(a);
  }
  const double r2 = config.radius_m * config.radius_m;
  const double min_cross = std::sin(config.min_angle_deg * kDegToRad);
  const double inv_r = 1.0 / config.radius_m, inv_v = 1.0 / zone.max_speed;
  struct Conflict {
    double key, se, sf, vf, te, tf;
  };
  std::vector<Conflict> found;
  for (size_t j = 0; j < egos.size(); ++j) {
    const int e = egos[j];
    const Kinematics& k = all[e];
    found.clear();
    const double te_speed = std::max(k.speed, 1.0);
    for (size_t i = 0; i < n; ++i) {
      if (static_cast<int>(i) == e) continue;
      const double rx = all[i].x - k.x, ry = all[i].y - k.y;
      if (rx * rx + ry * ry > r2) continue;
      // Rays p_e + s_e h_e = p_f + s_f h_f.
      const double cross = hx[e] * hy[i] - hy[e] * hx[i];
      if (std::abs(cross) < min_cross) continue;  // (anti)parallel: no crossing
      const double se = (rx * hy[i] - ry * hx[i]) / cross;
      const double sf = (rx * hy[e] - ry * hx[e]) / cross;
      if (se < -config.reach_back_m || sf < -config.reach_back_m || se > config.radius_m ||
          sf > config.radius_m) {
        continue;
      }
      const double te = std::max(se, 0.0) / te_speed;
      const double tf = std::max(sf, 0.0) / std::max(all[i].speed, 1.0);
      found.push_back({std::max(te, tf), se, sf, all[i].speed, te, tf});
      if (te < 3.0 && tf < 3.0 && std::abs(te - tf) < 1.5) (*danger)[j] = 1.0f;
    }
    if (out == nullptr) continue;
    float* o = out->col(static_cast<Eigen::Index>(j)).data() + row0;
    const double dx = zone.x - k.x, dy = zone.y - k.y;
    const double d = std::sqrt(dx * dx + dy * dy);
    o[0] = Clip(k.speed * inv_v);
    o[1] = Clip(d / zone.radius_m);
    o[2] = d > 1e-6 ? Clip((dx * hx[e] + dy * hy[e]) / d) : 1.0f;
    o[3] = d <= zone.radius_m ? 1.0f : -1.0f;
    const size_t keep = std::min(found.size(), static_cast<size_t>(config.slots));
    std::partial_sort(found.begin(), found.begin() + static_cast<std::ptrdiff_t>(keep),
                      found.end(),
                      [](const Conflict& a, const Conflict& b) { return a.key < b.key; });
    for (int s = 0; s < config.slots; ++s) {
      float* slot = o + 4 + 6 * s;
      if (static_cast<size_t>(s) < keep) {
        const Conflict& c = found[static_cast<size_t>(s)];
        slot[0] = 1.0f;
        slot[1] = Clip(c.se * inv_r);
        slot[2] = Clip(c.sf * inv_r);
        slot[3] = Clip(c.vf * inv_v);
        slot[4] = Clip((c.te - c.tf) / 5.0);
        slot[5] = Clip(c.tf / 10.0);
      } else {
        slot[0] = -1.0f;
        slot[1] = 1.0f;
        slot[2] = 1.0f;
        slot[3] = 0.0f;
        slot[4] = 1.0f;
        slot[5] = 1.0f;
      }
    }
  }
}

}  // namespace mtc::worker
