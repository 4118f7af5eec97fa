// The RV observation of ARCHITECTURE.md "Environment", made exact.
//
// Ego frame: y points along the ego's heading (forward), x to its right.
// SUMO's angle θ is clockwise from north, so forward = (sin θ, cos θ) and
// right = (cos θ, -sin θ) in network coordinates. Velocities are speed along
// each vehicle's own heading; relative velocity is v_other - v_ego, rotated
// into the ego frame.
//
// A vehicle is in the front region when 0 <= y <= front_m and |x| <= lateral_m,
// in the rear region when -rear_m <= y < 0 and |x| <= lateral_m. Within each
// region the nearest (Euclidean distance; equal distances in the order of the
// input) come first; at most front_slots and
// rear_slots are kept. Each slot is (x / lateral_m, y / region length,
// vx / max_speed, vy / max_speed), each clipped to [-1, 1]. Front slots come
// first, then rear slots. Missing front slots are (1, 1, 1, 1), missing rear
// slots (-1, -1, -1, -1). With the defaults: 10 front + 5 rear = 60 floats.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace mtc::worker {

struct ObservationConfig {
  double front_m = 50;   // d_f
  double rear_m = 20;    // d_b
  double lateral_m = 5;  // d
  int front_slots = 10;  // N_f
  int rear_slots = 5;    // N_b
  double max_speed = 0;  // velocity normalizer (m/s); 0: the scenario's fastest lane
  int dim() const { return 4 * (front_slots + rear_slots); }
};

// Position and velocity of one vehicle, as the observation needs it.
struct Kinematics {
  double x = 0, y = 0;
  double angle_deg = 0;
  double speed = 0;
};

// The "conflict" observation's extra features, after the paper's floats
// (ConflictFeatures::dim() = 4 + 6 * slots; 28 with the defaults: 88 in all).
// Ego (4): speed / max_speed; distance to the control zone's centre / zone
// radius (clipped to 1); cos of the angle between the ego's heading and the
// direction to the centre (1: driving at it); 1 inside the zone, else -1.
// Conflict slots (6 each): another vehicle within radius_m whose heading
// differs from the ego's by more than min_angle_deg, and whose forward ray
// meets the ego's forward ray at a point P ahead of both (distances s_e, s_f
// from each front bumper in [-reach_back_m, radius_m]: a point under a
// vehicle's own body still counts). t = s / max(v, 1 m/s) is the time to
// reach P. The `slots` soonest conflicts (smallest max(t_e, t_f)) are kept,
// each as (1, s_e / radius, s_f / radius, v_f / max_speed, clip((t_e - t_f)
// / 5 s), clip(t_f / 10 s)); missing slots are (-1, 1, 1, 0, 1, 1). All
// values in [-1, 1]. Parallel or diverging paths (rays that do not meet
// ahead) are not conflicts. An ego is in danger when some conflict has both
// t below 3 s and |t_e - t_f| below 1.5 s (the learning signal's
// conflict_cost).
struct ConflictConfig {
  double radius_m = 60;
  double min_angle_deg = 25;
  double reach_back_m = 5;
  int slots = 4;
  int dim() const { return 4 + 6 * slots; }
};

struct ConflictZone {
  double x = 0, y = 0, radius_m = 1;
  double max_speed = 13.89;  // > 0
};

// Writes rows [row0, row0 + config.dim()) of column j of *out (when out is
// not null; out must have the rows and egos.size() columns) and (*danger)[j]
// (resized to egos.size()) for each ego j. Pure; O(egos x all).
void BuildConflictFeatures(const std::vector<Kinematics>& all, const std::vector<int>& egos,
                           const ConflictZone& zone, const ConflictConfig& config, int row0,
                           Eigen::MatrixXf* out, std::vector<float>* danger);

// Builds observations for vehicles `egos` (indices into `all`) against every
// other vehicle in `all`. Neighbour search: vehicles sorted by grid cell;
// per ego only the cells under the bounding box of its region are scanned.
// Reusable (keeps its buffers); not thread-safe.
class ObservationBuilder {
 public:
  explicit ObservationBuilder(ObservationConfig config);
  const ObservationConfig& config() const { return config_; }
  // *out is resized to dim() x egos.size(); column j is egos[j]'s observation.
  // config.max_speed must be > 0 (checked).
  void Build(const std::vector<Kinematics>& all, const std::vector<int>& egos,
             Eigen::MatrixXf* out);

 private:
  struct Candidate {
    double dist2;
    int id;                       // index into `all` (tie-break: SUMO's order)
    double lat, lon, vlat, vlon;  // ego frame, not yet normalized
  };
  // The dense grid over the vehicles' bounding box (cells cx in [0, nx), cy
  // in [0, ny)).
  struct Grid {
    double min_x = 0, min_y = 0, inv_cell = 1;
    int64_t nx = 1, ny = 1;
    void CellOf(double x, double y, int64_t* cx, int64_t* cy) const;
  };
  // Phases of Build (observation.cc).
  static Grid GridOver(const std::vector<Kinematics>& all);
  void SortIntoGrid(const std::vector<Kinematics>& all, const Grid& grid);
  void Gather(const std::vector<Kinematics>& all, const Grid& grid, int e);
  static void Nearest(std::vector<Candidate>* c, int k);
  static float* FillSlots(float* col, const std::vector<Candidate>& c, int slots, double inv_lat,
                          double inv_lon, double inv_v, float pad);
  ObservationConfig config_;
  std::vector<int> cell_;          // grid cell of each vehicle
  std::vector<int> start_, fill_;  // first sorted index of each cell (+ the end); fill cursor
  // Per vehicle in cell order (structure of arrays for the candidate scan).
  std::vector<double> sx_, sy_, svx_, svy_;
  std::vector<int> sid_;
  std::vector<double> vx_, vy_, fx_, fy_;
  std::vector<Candidate> front_, rear_;
};

}  // namespace mtc::worker
