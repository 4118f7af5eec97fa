#include "scenarios/topology.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <optional>
#include <queue>
#include <set>
#include <unordered_map>
#include <unordered_set>

#include "scenarios/geo.h"

namespace mtc::scenarios {
namespace {

// Tuning constants of the zone search, in metres unless said otherwise.
constexpr double kMaxRingPerimeter = 1200;  // larger one-way cycles are city blocks
constexpr double kMinRingPerimeter = 15;
constexpr double kMaxNodeTurnFraction = 0.8;  // of 360°, turned at nodes rather than along edges
constexpr double kRingSearchSlack = 60;       // ring centroid may be this far beyond its radius
constexpr double kIntersectionSearch = 60;    // junctions this close to the centre compete by size
constexpr double kClusterEdge = 25;           // unjoined junction parts linked by shorter edges
constexpr double kZoneMargin = 5;
constexpr double kLegProbe = 10;             // legs are told apart this far outside the zone
constexpr double kLegMerge = 16;             // carriageways closer than this at both
constexpr double kLegMergeFar = 24;          // ... probes (near, far) form one leg
constexpr double kArmParallel = M_PI / 9;    // carriageways of one arm: within 20° of parallel
constexpr double kArmSide = M_PI / 3;        // ... seen from the centre within 60° of each other
constexpr double kMaxMedian = 40;            // ... and at most this far apart
constexpr double kLegFarProbe = 45;          // the arms' direction is taken between the probes
constexpr double kArmStraight = 15;          // ... when the arm runs that far between them
constexpr double kMaxSmoothTurn = M_PI / 3;  // a ring does not turn sharper at a node
constexpr double kFarRing = 250;             // rings this far away still beat far junctions
constexpr size_t kMaxCandidates = 200;

double Dist(Point a, Point b) { return std::hypot(a.x - b.x, a.y - b.y); }

double Heading(Point a, Point b) { return std::atan2(b.y - a.y, b.x - a.x); }

double WrapAngle(double a) {
  while (a > M_PI) a -= 2 * M_PI;
  while (a < -M_PI) a += 2 * M_PI;
  return a;
}

const std::vector<Point>& EdgeShape(const NetEdge& e) {
  static const std::vector<Point> kEmpty;
  return e.lanes.empty() ? kEmpty : e.lanes.front().shape;
}

double EdgeLength(const NetEdge& e) { return e.lanes.empty() ? 0 : e.lanes.front().length; }

// The point where `shape`, walked from its start, first gets `radius` away
// from `centre`; nullopt when it never does.
std::optional<Point> ProbeAlong(const std::vector<Point>& shape, Point centre, double radius) {
  for (size_t i = 0; i < shape.size(); ++i) {
    if (Dist(shape[i], centre) < radius) continue;
    if (i == 0) return shape[0];
    // Interpolate on the segment that crosses the circle (bisection: the
    // distance is not monotonic along a segment in general, but it is from
    // inside to outside here).
    Point a = shape[i - 1], b = shape[i];
    for (int k = 0; k < 30; ++k) {
      Point m{(a.x + b.x) / 2, (a.y + b.y) / 2};
      (Dist(m, centre) < radius ? a : b) = m;
    }
    return b;
  }
  return std::nullopt;
}

struct Ring {
  std::vector<std::string> nodes;
  std::string kind;
  Point centroid;
  double radius = 0;
};

class ZoneFinder {
 public:
  explicit ZoneFinder(const Network& net) : net_(net) {
    for (size_t i = 0; i < net.edges.size(); ++i) {
      const NetEdge& e = net.edges[i];
      if (e.PassengerLanes() == 0 || e.from == e.to) continue;
      if (!net.junction_index.count(e.from) || !net.junction_index.count(e.to)) continue;
      drivable_.push_back(i);
      out_[e.from].push_back(i);
      in_[e.to].push_back(i);
      neighbours_[e.from].insert(e.to);
      neighbours_[e.to].insert(e.from);
      pairs_.insert(e.from + "\n" + e.to);
    }
  }

  bool HasDrivableEdges() const { return !drivable_.empty(); }

  const NetJunction& Junction(const std::string& id) const {
    return net_.junctions[net_.junction_index.at(id)];
  }

  size_t Degree(const std::string& id) const {
    auto it = neighbours_.find(id);
    return it == neighbours_.end() ? 0 : it->second.size();
  }

  int LanesAt(const std::string& id) const {
    int n = 0;
    if (auto it = in_.find(id); it != in_.end())
      for (size_t e : it->second) n += net_.edges[e].PassengerLanes();
    if (auto it = out_.find(id); it != out_.end())
      for (size_t e : it->second) n += net_.edges[e].PassengerLanes();
    return n;
  }

  // A ring from its cycle's nodes.
  Ring MakeRing(std::vector<std::string> nodes, std::string kind) const {
    Ring r;
    r.nodes = std::move(nodes);
    r.kind = std::move(kind);
    for (const auto& id : r.nodes) {
      r.centroid.x += Junction(id).position.x / r.nodes.size();
      r.centroid.y += Junction(id).position.y / r.nodes.size();
    }
    for (const auto& id : r.nodes)
      r.radius = std::max(r.radius, Dist(r.centroid, Junction(id).position));
    return r;
  }

  std::vector<Ring> Rings() const {
    std::vector<Ring> rings;
    for (const auto& ra : net_.roundabouts) {
      std::vector<std::string> nodes;
      for (const auto& id : ra.nodes)
        if (net_.junction_index.count(id)) nodes.push_back(id);
      if (!nodes.empty()) rings.push_back(MakeRing(nodes, "roundabout-element"));
    }
    for (auto& r : OneWayCurvedCycles()) rings.push_back(std::move(r));
    return rings;
  }

  // No edge runs the other way between the same junctions.
  bool IsOneWay(const NetEdge& e) const { return !pairs_.count(e.to + "\n" + e.from); }

 private:
  // Shortest one-way path from `start` back to `goal` (Dijkstra over one-way
  // edges, bounded by `budget` metres); returns edge indices, empty if none.
  std::vector<size_t> ShortestOneWayPath(const std::string& start, const std::string& goal,
                                         double budget) const {
    std::unordered_map<std::string, double> dist;
    std::unordered_map<std::string, size_t> via;
    using Item = std::pair<double, std::string>;
    std::priority_queue<Item, std::vector<Item>, std::greater<>> queue;
    dist[start] = 0;
    queue.push({0, start});
    while (!queue.empty()) {
      auto [d, node] = queue.top();
      queue.pop();
      if (d > dist[node]) continue;
      if (node == goal) break;
      auto it = out_.find(node);
      if (it == out_.end()) continue;
      for (size_t ei : it->second) {
        const NetEdge& e = net_.edges[ei];
        if (!IsOneWay(e)) continue;
        double nd = d + EdgeLength(e);
        if (nd > budget) continue;
        auto found = dist.find(e.to);
        if (found == dist.end() || nd < found->second) {
          dist[e.to] = nd;
          via[e.to] = ei;
          queue.push({nd, e.to});
        }
      }
    }
    std::vector<size_t> path;
    if (!via.count(goal)) return path;
    for (std::string node = goal; node != start;) {
      size_t ei = via.at(node);
      path.push_back(ei);
      node = net_.edges[ei].from;
      if (path.size() > 200) return {};
    }
    std::reverse(path.begin(), path.end());
    return path;
  }

  // Follows the straightest one-way continuation from `start` until it comes
  // back to `start` (a cycle) or turns sharply / runs too long (none).
  std::vector<size_t> SmoothestOneWayCycle(size_t start) const {
    std::vector<size_t> path = {start};
    std::set<size_t> on_path = {start};
    double length = EdgeLength(net_.edges[start]);
    size_t current = start;
    while (path.size() < 60 && length <= kMaxRingPerimeter) {
      const auto& shape = EdgeShape(net_.edges[current]);
      auto it = out_.find(net_.edges[current].to);
      if (shape.size() < 2 || it == out_.end()) return {};
      double heading = Heading(shape[shape.size() - 2], shape.back());
      size_t best = current;
      double best_turn = kMaxSmoothTurn;
      for (size_t cand : it->second) {
        const NetEdge& ce = net_.edges[cand];
        const auto& cs = EdgeShape(ce);
        if (!IsOneWay(ce) || cs.size() < 2) continue;
        double turn = std::fabs(WrapAngle(Heading(cs[0], cs[1]) - heading));
        if (turn < best_turn) {
          best_turn = turn;
          best = cand;
        }
      }
      if (best == current) return {};
      if (best == start) return path;
      if (!on_path.insert(best).second) return {};  // a loop not through start
      path.push_back(best);
      length += EdgeLength(net_.edges[best]);
      current = best;
    }
    return {};
  }

  // Roundabouts netconvert did not tag: cycles of one-way edges whose turning
  // happens mostly along curved edges rather than at the nodes (which tells a
  // ring from a block of one-way streets or an unjoined divided crossing).
  std::vector<Ring> OneWayCurvedCycles() const {
    std::vector<Ring> rings;
    std::set<std::set<size_t>> seen;
    std::vector<std::vector<size_t>> cycles;
    for (size_t ei : drivable_) {
      const NetEdge& first = net_.edges[ei];
      if (!IsOneWay(first)) continue;
      // Two cycles through each one-way edge: the shortest way back, and the
      // smoothest (straightest continuation at every node: a ring cut by a
      // road through its middle is not the shortest cycle, but it is smooth).
      std::vector<size_t> shortest = {ei};
      std::vector<size_t> rest =
          ShortestOneWayPath(first.to, first.from, kMaxRingPerimeter - EdgeLength(first));
      if (!rest.empty()) {
        shortest.insert(shortest.end(), rest.begin(), rest.end());
        cycles.push_back(std::move(shortest));
      }
      std::vector<size_t> smooth = SmoothestOneWayCycle(ei);
      if (!smooth.empty()) cycles.push_back(std::move(smooth));
    }
    for (const std::vector<size_t>& cycle : cycles) {
      const NetEdge& first = net_.edges[cycle.front()];
      std::set<size_t> key(cycle.begin(), cycle.end());
      if (!seen.insert(key).second) continue;
      double perimeter = 0, node_turn = 0;
      bool ok = true;
      for (size_t k = 0; k < cycle.size(); ++k) {
        const auto& a = EdgeShape(net_.edges[cycle[k]]);
        const auto& b = EdgeShape(net_.edges[cycle[(k + 1) % cycle.size()]]);
        perimeter += EdgeLength(net_.edges[cycle[k]]);
        if (a.size() < 2 || b.size() < 2) {
          ok = false;
          break;
        }
        node_turn += std::fabs(WrapAngle(Heading(b[0], b[1]) - Heading(a[a.size() - 2], a.back())));
      }
      spdlog::debug("one-way cycle from {}: {} edges, perimeter {:.0f} m, node turn {:.2f} turns",
                    first.id, cycle.size(), perimeter, node_turn / (2 * M_PI));
      if (!ok || perimeter < kMinRingPerimeter || perimeter > kMaxRingPerimeter) continue;
      if (node_turn > kMaxNodeTurnFraction * 2 * M_PI) continue;
      std::vector<std::string> nodes;
      for (size_t e : cycle) nodes.push_back(net_.edges[e].from);
      rings.push_back(MakeRing(nodes, "ring"));
    }
    return rings;
  }

 public:
  // Where the arm that `edge` belongs to is `radius` from `centre`: walks
  // away from the zone (upstream for an incoming edge, downstream for an
  // outgoing one), taking the straightest continuation at each junction.
  // Never steps onto an edge that touches the zone again.
  Point Probe(size_t edge, bool incoming, Point centre, double radius,
              const std::set<std::string>& zone) const {
    size_t current = edge;
    std::set<size_t> visited;
    for (int step = 0; step < 8 && visited.insert(current).second; ++step) {
      std::vector<Point> shape = EdgeShape(net_.edges[current]);
      if (incoming) std::reverse(shape.begin(), shape.end());
      if (auto p = ProbeAlong(shape, centre, radius)) return *p;
      const std::string& node = incoming ? net_.edges[current].from : net_.edges[current].to;
      const auto& next_edges = incoming ? in_ : out_;
      auto it = next_edges.find(node);
      if (it == next_edges.end()) return shape.back();
      if (shape.size() < 2) return shape.back();
      double heading = Heading(shape[shape.size() - 2], shape.back());
      double best_turn = M_PI / 2;  // sharper turns leave the arm
      size_t best = current;
      for (size_t cand : it->second) {
        std::vector<Point> cs = EdgeShape(net_.edges[cand]);
        const NetEdge& ce = net_.edges[cand];
        if (cs.size() < 2 || visited.count(cand) || zone.count(ce.from) || zone.count(ce.to))
          continue;
        if (incoming) std::reverse(cs.begin(), cs.end());
        if (Dist(cs.back(), centre) < Dist(cs.front(), centre)) continue;  // heads back in
        double turn = std::fabs(WrapAngle(Heading(cs[0], cs[1]) - heading));
        if (turn < best_turn) {
          best_turn = turn;
          best = cand;
        }
      }
      if (best == current) return shape.back();
      current = best;
    }
    std::vector<Point> shape = EdgeShape(net_.edges[current]);
    return incoming ? shape.front() : shape.back();
  }

  const Network& net_;
  std::vector<size_t> drivable_;
  std::unordered_map<std::string, std::vector<size_t>> out_, in_;
  std::unordered_map<std::string, std::set<std::string>> neighbours_;
  std::unordered_set<std::string> pairs_;
};

// Two one-way carriageways (one in, one out) of one divided arm: both run, between
// their near and far probe points, away from the zone in
// nearly the same direction, on the same side of it, side by side (a median
// up to kMaxMedian wide).
bool SameArm(Point anchor_a, Point probe_a, Point anchor_b, Point probe_b, Point centre) {
  double la = Dist(anchor_a, probe_a), lb = Dist(anchor_b, probe_b);
  if (la < kArmStraight || lb < kArmStraight) return false;
  double ha = Heading(anchor_a, probe_a), hb = Heading(anchor_b, probe_b);
  if (std::fabs(WrapAngle(ha - hb)) > kArmParallel) return false;
  if (std::fabs(WrapAngle(Heading(centre, probe_a) - Heading(centre, probe_b))) > kArmSide)
    return false;
  // Distance of b's probe from the line through a.
  double ux = (probe_a.x - anchor_a.x) / la, uy = (probe_a.y - anchor_a.y) / la;
  double offset = std::fabs((probe_b.x - anchor_a.x) * uy - (probe_b.y - anchor_a.y) * ux);
  return offset < kMaxMedian;
}

// Union-find over leg candidates.
struct Disjoint {
  std::vector<size_t> parent;
  explicit Disjoint(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  size_t Find(size_t i) { return parent[i] == i ? i : parent[i] = Find(parent[i]); }
  void Join(size_t a, size_t b) { parent[Find(a)] = Find(b); }
};

// Where to look: the network's centre, or the centre of the hinted
// geographic bounds.
Point SearchCentre(const Network& net, const TopologyHints& hints) {
  const NetLocation& loc = net.location;
  Point centre{(loc.conv_min_x + loc.conv_max_x) / 2, (loc.conv_min_y + loc.conv_max_y) / 2};
  if (hints.geo_bounds) {
    const auto& b = *hints.geo_bounds;
    auto projected =
        LonLatToNet(loc, (b.min_lon() + b.max_lon()) / 2, (b.min_lat() + b.max_lat()) / 2);
    if (projected.ok()) centre = *projected;
  }
  return centre;
}

// The junctions of an intersection around `seed`: parts of an unjoined
// junction, linked to it by short edges, and the nodes they enclose.
std::vector<std::string> JunctionCluster(const ZoneFinder& finder, const Network& net,
                                         const std::string& seed) {
  // Parts of an unjoined junction: linked to it by short edges.
  std::set<std::string> members = {seed};
  std::vector<std::string> frontier = {seed};
  Point seed_pos = finder.Junction(seed).position;
  while (!frontier.empty()) {
    std::string id = frontier.back();
    frontier.pop_back();
    for (const auto* adjacency : {&finder.out_, &finder.in_}) {
      auto it = adjacency->find(id);
      if (it == adjacency->end()) continue;
      for (size_t ei : it->second) {
        const NetEdge& e = net.edges[ei];
        const std::string& other = e.from == id ? e.to : e.from;
        const NetJunction& oj = finder.Junction(other);
        if (members.count(other) || EdgeLength(e) > kClusterEdge || oj.type == "dead_end" ||
            finder.Degree(other) < 3 || Dist(oj.position, seed_pos) > kIntersectionSearch)
          continue;
        members.insert(other);
        frontier.push_back(other);
      }
    }
  }
  // Nodes whose every neighbour is a member (links inside a channelized
  // junction) are members too.
  std::set<std::string> enclosed;
  for (const auto& m : members) {
    for (const auto* adjacency : {&finder.out_, &finder.in_}) {
      auto it = adjacency->find(m);
      if (it == adjacency->end()) continue;
      for (size_t ei : it->second) {
        const NetEdge& e = net.edges[ei];
        const std::string& other = e.from == m ? e.to : e.from;
        if (members.count(other) || finder.Degree(other) < 2) continue;
        const auto& around = finder.neighbours_.at(other);
        if (std::all_of(around.begin(), around.end(),
                        [&](const std::string& n) { return members.count(n) > 0; }))
          enclosed.insert(other);
      }
    }
  }
  members.insert(enclosed.begin(), enclosed.end());
  return std::vector<std::string>(members.begin(), members.end());
}

struct Candidate {
  std::vector<std::string> nodes;
  std::string kind;
};

// Candidate zones in order of preference; the first with enough legs wins.
std::vector<Candidate> ZoneCandidates(const ZoneFinder& finder, const Network& net,
                                      const Point& centre) {
  std::vector<Candidate> candidates;
  std::vector<Ring> rings = finder.Rings();
  // Nearest first; netconvert's own roundabouts before structurally found rings.
  std::sort(rings.begin(), rings.end(), [&](const Ring& x, const Ring& y) {
    return Dist(x.centroid, centre) + (x.kind == "ring" ? 1.0 : 0.0) <
           Dist(y.centroid, centre) + (y.kind == "ring" ? 1.0 : 0.0);
  });
  for (const Ring& ring : rings) {
    double d = Dist(ring.centroid, centre);
    spdlog::debug(
        "ring candidate ({}) at {}: {} nodes, radius {:.0f} m, {:.0f} m from ({:.0f},{:.0f})",
        ring.kind, ring.nodes.front(), ring.nodes.size(), ring.radius, d, centre.x, centre.y);
    if (d <= std::max(kIntersectionSearch, ring.radius + kRingSearchSlack))
      candidates.push_back({ring.nodes, ring.kind});
  }
  // Then junctions near the centre, largest (by lanes) first.
  std::vector<std::pair<double, std::string>> near, all;
  for (const NetJunction& j : net.junctions) {
    if (j.type == "dead_end" || finder.Degree(j.id) < 3) continue;
    double d = Dist(j.position, centre);
    all.push_back({d, j.id});
    if (d <= kIntersectionSearch) near.push_back({-finder.LanesAt(j.id) + d * 1e-6, j.id});
  }
  std::sort(near.begin(), near.end());
  std::sort(all.begin(), all.end());
  for (const auto& [score, id] : near)
    candidates.push_back({JunctionCluster(finder, net, id), "intersection"});
  // Then rings further out, then any junction, nearest first.
  for (const Ring& ring : rings)
    if (Dist(ring.centroid, centre) <= kFarRing) candidates.push_back({ring.nodes, ring.kind});
  for (const auto& [d, id] : all)
    if (d > kIntersectionSearch)
      candidates.push_back({JunctionCluster(finder, net, id), "intersection"});
  return candidates;
}

// A candidate zone measured: its junctions, circle, lanes across its
// boundary and legs (arms).
struct ZoneShape {
  std::vector<std::string> zone;  // sorted, unique
  Point zc;
  double radius = 0;
  uint32_t incoming = 0, outgoing = 0, leg_count = 0;
};

// Zone centre and radius from the member junctions' positions and shapes.
void ZoneCircle(const ZoneFinder& finder, ZoneShape* z) {
  z->zc = Point{};
  for (const auto& id : z->zone) {
    z->zc.x += finder.Junction(id).position.x / z->zone.size();
    z->zc.y += finder.Junction(id).position.y / z->zone.size();
  }
  z->radius = 0;
  for (const auto& id : z->zone) {
    const NetJunction& j = finder.Junction(id);
    z->radius = std::max(z->radius, Dist(z->zc, j.position));
    for (const Point& p : j.shape) z->radius = std::max(z->radius, Dist(z->zc, p));
  }
  z->radius += kZoneMargin;
}

// Boundary edges, grouped into legs (arms): lanes in and out, and the legs.
void ZoneLegs(const ZoneFinder& finder, const Network& net, ZoneShape* z) {
  std::set<std::string> in_zone(z->zone.begin(), z->zone.end());
  struct Boundary {
    size_t edge;
    bool incoming;
    std::string outside;
    Point probe;  // on the arm, just outside the zone
    Point far;    // further out on the same arm
  };
  std::vector<Boundary> boundary;
  for (size_t ei : finder.drivable_) {
    const NetEdge& e = net.edges[ei];
    bool from_in = in_zone.count(e.from) > 0, to_in = in_zone.count(e.to) > 0;
    if (from_in == to_in || EdgeShape(e).empty()) continue;
    boundary.push_back({ei, to_in, to_in ? e.from : e.to,
                        finder.Probe(ei, to_in, z->zc, z->radius + kLegProbe, in_zone),
                        finder.Probe(ei, to_in, z->zc, z->radius + kLegFarProbe, in_zone)});
  }
  for (const auto& bd : boundary) {
    spdlog::trace("  boundary {} ({}), outside {}, probe ({:.0f},{:.0f})", net.edges[bd.edge].id,
                  bd.incoming ? "in" : "out", bd.outside, bd.probe.x, bd.probe.y);
  }
  Disjoint legs(boundary.size());
  for (size_t x = 0; x < boundary.size(); ++x) {
    for (size_t y = x + 1; y < boundary.size(); ++y) {
      if (boundary[x].outside == boundary[y].outside ||
          (Dist(boundary[x].probe, boundary[y].probe) < kLegMerge &&
           Dist(boundary[x].far, boundary[y].far) < kLegMergeFar) ||
          (boundary[x].incoming != boundary[y].incoming &&
           finder.IsOneWay(net.edges[boundary[x].edge]) &&
           finder.IsOneWay(net.edges[boundary[y].edge]) &&
           SameArm(boundary[x].probe, boundary[x].far, boundary[y].probe, boundary[y].far, z->zc)))
        legs.Join(x, y);
    }
  }
  std::set<size_t> roots;
  z->incoming = z->outgoing = 0;
  for (size_t i = 0; i < boundary.size(); ++i) {
    roots.insert(legs.Find(i));
    uint32_t lanes = static_cast<uint32_t>(net.edges[boundary[i].edge].PassengerLanes());
    (boundary[i].incoming ? z->incoming : z->outgoing) += lanes;
  }
  z->leg_count = static_cast<uint32_t>(roots.size());
}

// The statistics of the chosen zone.
void FillStats(const Network& net, const TopologyHints& hints, const ZoneFinder& finder,
               const ZoneShape& z, TopologyAnalysis* analysis) {
  const NetLocation& loc = net.location;
  mtc::v1::TopologyStats& s = analysis->stats;
  s.set_category(analysis->zone_kind == "intersection" ? mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION
                                                       : mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT);
  if (!hints.source_label.empty() && hints.source_label != CategoryName(s.category())) {
    s.set_source_category(hints.source_label);
  }
  s.set_legs(z.leg_count);
  s.set_incoming_lanes(z.incoming);
  s.set_outgoing_lanes(z.outgoing);
  for (const auto& id : z.zone) s.add_junction_ids(id);
  s.set_zone_center_x(z.zc.x);
  s.set_zone_center_y(z.zc.y);
  s.set_zone_radius_m(z.radius);
  mtc::v1::Bounds* b = s.mutable_bounds();
  b->set_min_x(loc.conv_min_x);
  b->set_min_y(loc.conv_min_y);
  b->set_max_x(loc.conv_max_x);
  b->set_max_y(loc.conv_max_y);
  if (hints.geo_bounds) {
    b->set_min_lat(hints.geo_bounds->min_lat());
    b->set_min_lon(hints.geo_bounds->min_lon());
    b->set_max_lat(hints.geo_bounds->max_lat());
    b->set_max_lon(hints.geo_bounds->max_lon());
  } else if (loc.proj_parameter.find("+proj") != std::string::npos) {
    b->set_min_lon(loc.orig_min_x);
    b->set_min_lat(loc.orig_min_y);
    b->set_max_lon(loc.orig_max_x);
    b->set_max_lat(loc.orig_max_y);
  }
  s.set_country(hints.country);
  s.set_has_signals(net.traffic_lights > 0);
  s.set_edges(static_cast<uint32_t>(finder.drivable_.size()));
  s.set_junctions(static_cast<uint32_t>(net.junctions.size()));
}

}  // namespace

// Phases: the search centre, the candidate zones (ZoneCandidates), the first
// with enough legs (ZoneCircle, ZoneLegs), its statistics (FillStats).
StatusOr<TopologyAnalysis> AnalyzeTopology(const Network& net, const TopologyHints& hints) {
  ZoneFinder finder(net);
  if (!finder.HasDrivableEdges()) {
    // netconvert removes roads that connect to nothing (--remove-edges.isolated).
    return InvalidArgument(
        "network has no junction: no drivable (passenger) road connects to another one");
  }
  const std::vector<Candidate> candidates = ZoneCandidates(finder, net, SearchCentre(net, hints));
  if (candidates.empty()) return InvalidArgument("network has no junction with at least 3 legs");

  TopologyAnalysis analysis;
  ZoneShape z;
  std::string first_failure;
  for (size_t c = 0; c < candidates.size() && c < kMaxCandidates; ++c) {
    z.zone = candidates[c].nodes;
    std::sort(z.zone.begin(), z.zone.end());
    z.zone.erase(std::unique(z.zone.begin(), z.zone.end()), z.zone.end());
    ZoneCircle(finder, &z);
    ZoneLegs(finder, net, &z);
    // A ring with two arms is still a roundabout; a crossing needs three.
    uint32_t min_legs = candidates[c].kind == "intersection" ? 3 : 2;
    spdlog::debug("zone candidate {} ({}, {} junctions): {} legs", z.zone.front(),
                  candidates[c].kind, z.zone.size(), z.leg_count);
    if (z.leg_count >= min_legs && z.incoming > 0 && z.outgoing > 0) {
      analysis.zone_kind = candidates[c].kind;
      break;
    }
    if (first_failure.empty()) {
      first_failure = "the zone at junction '" + z.zone.front() + "' has " +
                      std::to_string(z.leg_count) + " legs";
    }
  }
  if (analysis.zone_kind.empty()) {
    return InvalidArgument("network has no junction with at least 3 legs (" + first_failure + ")");
  }
  FillStats(net, hints, finder, z, &analysis);
  return analysis;
}

}  // namespace mtc::scenarios
