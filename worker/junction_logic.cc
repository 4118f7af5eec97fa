#include "worker/junction_logic.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <mutex>
#include <pugixml.hpp>
#include <sstream>

namespace mtc::worker {
namespace {

double SegmentDistance(const NetPoint& p, const NetPoint& a, const NetPoint& b) {
  const double dx = b.x - a.x, dy = b.y - a.y;
  const double len2 = dx * dx + dy * dy;
  double t = len2 > 0 ? ((p.x - a.x) * dx + (p.y - a.y) * dy) / len2 : 0.0;
  t = std::clamp(t, 0.0, 1.0);
  const double qx = a.x + t * dx - p.x, qy = a.y + t * dy - p.y;
  return std::sqrt(qx * qx + qy * qy);
}

double PointToPolyline(const NetPoint& p, const std::vector<NetPoint>& line) {
  if (line.size() == 1) return std::hypot(p.x - line[0].x, p.y - line[0].y);
  double best = 1e300;
  for (size_t i = 0; i + 1 < line.size(); ++i)
    best = std::min(best, SegmentDistance(p, line[i], line[i + 1]));
  return best;
}

// Points every `step` metres along `line` (first and last included), with
// their offsets from the start.
void Sample(const std::vector<NetPoint>& line, double step, std::vector<NetPoint>* pts,
            std::vector<double>* at) {
  pts->clear();
  at->clear();
  if (line.empty()) return;
  pts->push_back(line[0]);
  at->push_back(0);
  double s = 0;
  for (size_t i = 0; i + 1 < line.size(); ++i) {
    const double dx = line[i + 1].x - line[i].x, dy = line[i + 1].y - line[i].y;
    const double len = std::hypot(dx, dy);
    const int n = std::max(1, static_cast<int>(std::ceil(len / step)));
    for (int k = 1; k <= n; ++k) {
      const double t = static_cast<double>(k) / n;
      pts->push_back({line[i].x + t * dx, line[i].y + t * dy});
      at->push_back(s + t * len);
    }
    s += len;
  }
}

struct Box {
  double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
  void Add(const NetPoint& p) {
    x0 = std::min(x0, p.x), y0 = std::min(y0, p.y);
    x1 = std::max(x1, p.x), y1 = std::max(y1, p.y);
  }
  bool Near(const Box& o, double w) const {
    return x0 - w <= o.x1 && o.x0 - w <= x1 && y0 - w <= o.y1 && o.y0 - w <= y1;
  }
};

// Bit `link` of a <request> bit string (rightmost character = link 0).
bool Bit(const std::string& bits, int link) {
  if (link < 0 || link >= static_cast<int>(bits.size())) return false;
  return bits[bits.size() - 1 - link] == '1';
}

// ":J_3_0" -> (":J_3", "0").
bool SplitLane(const std::string& lane, std::string* edge, std::string* index) {
  const size_t us = lane.rfind('_');
  if (us == std::string::npos || us == 0) return false;
  *edge = lane.substr(0, us);
  *index = lane.substr(us + 1);
  return true;
}

struct Connection {
  std::string from, to, from_lane_index, to_lane_index, via;
};

// Follows a connection's via lane through the chain of internal lanes (via
// internal junctions) to its normal destination, filling m's lanes, offsets,
// length and shape.
void FollowChain(const Connection& k,
                 const std::unordered_map<std::string, std::vector<NetPoint>>& lane_shape,
                 const std::unordered_map<std::string, double>& lane_length,
                 const std::unordered_map<std::string, std::vector<Connection>>& from_lane,
                 Movement* m) {
  std::string lane = k.via;
  for (int hop = 0; hop < 16 && !lane.empty(); ++hop) {
    auto sh = lane_shape.find(lane);
    if (sh == lane_shape.end()) break;
    m->lane_start.push_back(m->length);
    m->lanes.push_back(lane);
    auto len = lane_length.find(lane);
    m->length += len == lane_length.end() ? 0.0 : len->second;
    for (const NetPoint& p : sh->second) {
      if (!m->shape.empty() &&
          std::hypot(p.x - m->shape.back().x, p.y - m->shape.back().y) < 1e-6)
        continue;
      m->shape.push_back(p);
    }
    std::string edge, index;
    if (!SplitLane(lane, &edge, &index)) break;
    std::string next;
    auto it = from_lane.find(edge + "\t" + index);
    if (it != from_lane.end()) {
      for (const Connection& c : it->second) {
        if (c.to == k.to && !c.via.empty()) next = c.via;
      }
    }
    lane = next;
  }
}

// The <request>s of one junction, by link index.
struct Requests {
  std::vector<std::string> response, foes;
};

// What Read takes from the <net> besides the lanes themselves.
struct NetTables {
  std::unordered_map<std::string, std::vector<NetPoint>> lane_shape;  // internal lanes
  std::unordered_map<std::string, std::string> edge_to_node;  // normal edge -> its `to` junction
  std::unordered_map<std::string, Requests> requests;         // by junction
  // Internal lane -> its position in its junction's intLanes: the index of
  // the link (of its <request>) it belongs to. Connections carry linkIndex
  // only at signals, and there it is the signal's index.
  std::unordered_map<std::string, int> int_lane_link;
  // Connections by their from lane ("edge\tindex").
  std::unordered_map<std::string, std::vector<Connection>> from_lane;
  std::vector<Connection> normal;  // normal -> normal: one movement each
  std::unordered_map<std::string, bool> ring_edge;
};

// Parses `path` into *doc; *net is its root, a <net>.
Status LoadNet(const std::string& path, pugi::xml_document* doc, pugi::xml_node* net) {
  pugi::xml_parse_result parsed = doc->load_file(path.c_str());
  if (!parsed) {
    if (parsed.status == pugi::status_file_not_found) return NotFound(path + ": no such file");
    return DataLoss(path + ": XML error at byte " + std::to_string(parsed.offset) + ": " +
                    parsed.description());
  }
  *net = doc->child("net");
  if (!*net) return InvalidArgument(path + ": root element is not <net> (not a SUMO network)");
  return Status::Ok();
}

// The <request>s and intLanes of every non-internal junction.
void ReadJunctions(pugi::xml_node net, NetTables* t) {
  for (pugi::xml_node j : net.children("junction")) {
    if (std::strcmp(j.attribute("type").as_string(), "internal") == 0) continue;
    {
      std::istringstream is(j.attribute("intLanes").as_string());
      std::string lane;
      for (int i = 0; is >> lane; ++i) t->int_lane_link.emplace(lane, i);
    }
    Requests r;
    for (pugi::xml_node q : j.children("request")) {
      const int index = q.attribute("index").as_int(-1);
      if (index < 0) continue;
      if (static_cast<int>(r.response.size()) <= index) {
        r.response.resize(index + 1);
        r.foes.resize(index + 1);
      }
      r.response[index] = q.attribute("response").as_string();
      r.foes[index] = q.attribute("foes").as_string();
    }
    t->requests[j.attribute("id").as_string()] = std::move(r);
  }
}

// The connections: those from internal lanes by their from lane, those from
// a normal edge to a normal edge (known from the edges) as movements.
void ReadConnections(pugi::xml_node net, NetTables* t) {
  for (pugi::xml_node c : net.children("connection")) {
    Connection k;
    k.from = c.attribute("from").as_string();
    k.to = c.attribute("to").as_string();
    k.from_lane_index = c.attribute("fromLane").as_string();
    k.to_lane_index = c.attribute("toLane").as_string();
    k.via = c.attribute("via").as_string();
    if (k.from.empty() || k.to.empty()) continue;
    if (k.from[0] == ':') {
      t->from_lane[k.from + "\t" + k.from_lane_index].push_back(k);
    } else if (k.to[0] != ':' && t->edge_to_node.count(k.from) && t->edge_to_node.count(k.to)) {
      t->normal.push_back(k);  // normal -> normal: one movement
    }
  }
}

// The edges of every <roundabout>.
void ReadRoundabouts(pugi::xml_node net, NetTables* t) {
  for (pugi::xml_node r : net.children("roundabout")) {
    std::istringstream is(r.attribute("edges").as_string());
    std::string e;
    while (is >> e) t->ring_edge[e] = true;
  }
}

// The movement of normal connection `k` into *m: its lanes through the
// junction, link index and right of way. False (the reason in *unguarded)
// when there is no movement to guard; a movement without a <request> is
// kept, its reason noted too.
bool TraceMovement(const Connection& k, const NetTables& t,
                   const std::unordered_map<std::string, double>& lane_length,
                   std::map<std::string, std::string>* unguarded, Movement* m) {
  m->junction = t.edge_to_node.at(k.from);  // normal connections have a known from edge
  m->from_edge = k.from;
  m->to_edge = k.to;
  m->from_lane = k.from + "_" + k.from_lane_index;
  m->to_lane = k.to + "_" + k.to_lane_index;
  m->ring = t.ring_edge.count(k.from) > 0 && t.ring_edge.count(k.to) > 0;
  m->entry = t.ring_edge.count(k.from) == 0 && t.ring_edge.count(k.to) > 0;
  if (k.via.empty()) {
    unguarded->emplace(m->junction, m->junction + ": no internal lanes");
    return false;
  }
  FollowChain(k, t.lane_shape, lane_length, t.from_lane, m);
  if (m->shape.empty()) {
    unguarded->emplace(m->junction, m->junction + ": internal lane " + k.via + " has no shape");
    return false;
  }
  for (const std::string& l : m->lanes) {
    auto it = t.int_lane_link.find(l);
    if (it != t.int_lane_link.end()) {
      m->link_index = it->second;
      break;
    }
  }
  auto rq = t.requests.find(m->junction);
  if (m->link_index < 0 || rq == t.requests.end() ||
      m->link_index >= static_cast<int>(rq->second.response.size()) ||
      rq->second.response[m->link_index].empty()) {
    unguarded->emplace(m->junction, m->junction + ": no <request> for link " +
                                        std::to_string(m->link_index) +
                                        " (guarded by geometry, right of way unknown)");
  } else {
    const std::string& resp = rq->second.response[m->link_index];
    m->has_priority = resp.find('1') == std::string::npos;
  }
  return true;
}

}  // namespace

double PolylineDistance(const std::vector<NetPoint>& a, const std::vector<NetPoint>& b) {
  double best = 1e300;
  for (const NetPoint& p : a) best = std::min(best, PointToPolyline(p, b));
  for (const NetPoint& p : b) best = std::min(best, PointToPolyline(p, a));
  return best;
}

StatusOr<std::shared_ptr<const JunctionLogic>> JunctionLogic::Read(
    const std::string& path, const JunctionLogicConfig& config) {
  pugi::xml_document doc;
  pugi::xml_node net;
  if (Status st = LoadNet(path, &doc, &net); !st.ok()) return st;

  auto logic = std::make_shared<JunctionLogic>();
  NetTables t;
  for (pugi::xml_node e : net.children("edge")) {
    const std::string id = e.attribute("id").as_string();
    const std::string function = e.attribute("function").as_string();
    const bool internal = function == "internal";
    if (!internal && !function.empty() && function != "normal") continue;
    if (!internal) t.edge_to_node[id] = e.attribute("to").as_string();
    bool first = true;
    for (pugi::xml_node l : e.children("lane")) {
      const std::string lane = l.attribute("id").as_string();
      const double len = l.attribute("length").as_double();
      logic->lane_length_[lane] = len;
      if (logic->lane_index_.emplace(lane, static_cast<int>(logic->lane_index_.size())).second)
        logic->lane_length_at_.push_back(len);
      if (internal)
        t.lane_shape[lane] = mtc::scenarios::ParseShape(l.attribute("shape").as_string());
      if (!internal && first) logic->edge_length_[id] = len;
      first = false;
    }
  }
  ReadJunctions(net, &t);
  ReadConnections(net, &t);
  ReadRoundabouts(net, &t);

  std::map<std::string, std::string> unguarded;  // junction -> reason (sorted, once each)
  for (const Connection& k : t.normal) {
    Movement m;
    if (!TraceMovement(k, t, logic->lane_length_, &unguarded, &m)) continue;
    const int idx = static_cast<int>(logic->movements_.size());
    logic->between_[m.from_edge + "\t" + m.to_edge].push_back(idx);
    logic->from_lane_[m.from_lane + "\t" + m.to_edge].push_back(idx);
    logic->singles_.push_back(idx);
    m.to_lane_index = logic->LaneIndex(m.to_lane);
    for (const std::string& l : m.lanes) m.lane_indices.push_back(logic->LaneIndex(l));
    for (size_t i = 0; i < m.lanes.size(); ++i)
      logic->lane_movement_.emplace(m.lanes[i], std::make_pair(idx, m.lane_start[i]));
    logic->movements_.push_back(std::move(m));
  }
  for (auto& [junction, r] : t.requests) logic->foes_[junction] = r.foes;
  for (auto& [junction, reason] : unguarded) logic->unguarded_.push_back(reason);

  for (auto& [junction, r] : t.requests) logic->responses_[junction] = r.response;
  logic->BuildConflicts(config);
  return std::shared_ptr<const JunctionLogic>(std::move(logic));
}

// Every pair of movements whose shapes come within the width (bounding boxes
// first) or that end on one lane: their conflict areas, foes and right of way.
void JunctionLogic::BuildConflicts(const JunctionLogicConfig& config) {
  // Conflicts, pairwise (bounding boxes first).
  const int n = static_cast<int>(movements_.size());
  conflicts_.assign(n, {});
  const double w = config.conflict_width_m;
  std::vector<Box> box(n);
  std::vector<std::vector<NetPoint>> pts(n);
  std::vector<std::vector<double>> at(n);
  for (int i = 0; i < n; ++i) {
    for (const NetPoint& p : movements_[i].shape) box[i].Add(p);
    Sample(movements_[i].shape, config.sample_m, &pts[i], &at[i]);
  }
  // Conflict area of a along b: [first, last] offset within w (merge: to the end).
  auto area = [&](int a, int b, bool merge, double* in, double* out) {
    *in = -1;
    *out = -1;
    for (size_t k = 0; k < pts[a].size(); ++k) {
      if (PointToPolyline(pts[a][k], movements_[b].shape) < w) {
        if (*in < 0) *in = at[a][k];
        *out = at[a][k];
      }
    }
    if (merge) {
      if (*in < 0) *in = movements_[a].length;
      *out = movements_[a].length;
    }
    return *in >= 0;
  };
  for (int a = 0; a < n; ++a) {
    const Movement& ma = movements_[a];
    for (int b = a + 1; b < n; ++b) {
      const Movement& mb = movements_[b];
      if (ma.from_lane == mb.from_lane) continue;
      const bool merge = ma.to_lane == mb.to_lane;
      if (!merge && !box[a].Near(box[b], w)) continue;
      MovementConflict ca, cb;
      if (!area(a, b, merge, &ca.enter_m, &ca.leave_m)) continue;
      if (!area(b, a, merge, &cb.enter_m, &cb.leave_m)) continue;
      ca.other = b;
      cb.other = a;
      ca.other_enter_m = cb.enter_m;
      ca.other_leave_m = cb.leave_m;
      cb.other_enter_m = ca.enter_m;
      cb.other_leave_m = ca.leave_m;
      ca.merge = cb.merge = merge;
      ca.foe = cb.foe = AreFoes(a, b);
      if (ma.junction == mb.junction) {
        auto rq = responses_.find(ma.junction);
        if (rq != responses_.end()) {
          const auto& resp = rq->second;
          if (ma.link_index >= 0 && ma.link_index < static_cast<int>(resp.size()))
            ca.yields = Bit(resp[ma.link_index], mb.link_index);
          if (mb.link_index >= 0 && mb.link_index < static_cast<int>(resp.size()))
            cb.yields = Bit(resp[mb.link_index], ma.link_index);
        }
      }
      conflicts_[a].push_back(ca);
      conflicts_[b].push_back(cb);
    }
  }
  AddSiblingConflicts();
}

// A vehicle may change lanes on a multi-lane internal edge (SUMO's lane
// changer runs there too), onto a parallel movement: each movement also
// merges with what its siblings (movements sharing one of its internal edges)
// merge with, over the sibling's areas. (The siblings' crossing conflicts too
// cost more waiting than they saved collisions: worker/README.md.)
void JunctionLogic::AddSiblingConflicts() {
  const int n = static_cast<int>(movements_.size());
  std::unordered_map<std::string, std::vector<int>> by_edge;  // internal edge -> movements
  for (int m = 0; m < n; ++m) {
    for (const std::string& l : movements_[m].lanes) {
      const size_t us = l.rfind('_');
      if (us == std::string::npos) continue;
      std::vector<int>& v = by_edge[l.substr(0, us)];
      if (v.empty() || v.back() != m) v.push_back(m);
    }
  }
  const std::vector<std::vector<MovementConflict>> own = conflicts_;
  auto has = [&](int a, int b) {
    for (const MovementConflict& c : conflicts_[a])
      if (c.other == b) return true;
    return false;
  };
  for (const auto& [edge, ms] : by_edge) {
    if (ms.size() < 2) continue;
    for (int a : ms) {
      for (int sib : ms) {
        if (sib == a || movements_[sib].from_lane == movements_[a].from_lane) continue;
        for (const MovementConflict& cf : own[sib]) {
          const int o = cf.other;
          if (o == a || movements_[o].from_lane == movements_[a].from_lane || has(a, o)) continue;
          if (!cf.merge) continue;  // crossing conflicts of siblings: measured, too costly
          MovementConflict ca = cf;  // a, over the sibling's area
          MovementConflict co;       // and the other side
          co.other = a;
          co.enter_m = cf.other_enter_m;
          co.leave_m = cf.other_leave_m;
          co.other_enter_m = cf.enter_m;
          co.other_leave_m = cf.leave_m;
          co.merge = cf.merge;
          co.foe = ca.foe = AreFoes(a, o);
          co.yields = ca.yields = false;
          conflicts_[a].push_back(ca);
          conflicts_[o].push_back(co);
        }
      }
    }
  }
}

StatusOr<std::shared_ptr<const JunctionLogic>> JunctionLogic::ReadCached(
    const std::string& path, const JunctionLogicConfig& config) {
  static std::mutex mu;
  static std::map<std::string, std::shared_ptr<const JunctionLogic>> cache;
  char key_buf[64];
  std::snprintf(key_buf, sizeof(key_buf), "\t%.6g\t%.6g", config.conflict_width_m,
                config.sample_m);
  const std::string key = path + key_buf;
  {
    std::lock_guard<std::mutex> lock(mu);
    auto it = cache.find(key);
    if (it != cache.end()) return it->second;
  }
  auto read = Read(path, config);
  if (!read.ok()) return read.status();
  std::lock_guard<std::mutex> lock(mu);
  if (cache.size() > 64) cache.clear();  // bounded: a worker sees few nets at a time
  cache[key] = *read;
  return *read;
}

const std::vector<int>& JunctionLogic::Between(const std::string& from,
                                               const std::string& to) const {
  static const std::vector<int> kNone;
  auto it = between_.find(from + "\t" + to);
  return it == between_.end() ? kNone : it->second;
}

const std::vector<int>& JunctionLogic::FromLane(const std::string& from_lane,
                                                const std::string& to) const {
  static const std::vector<int> kNone;
  auto it = from_lane_.find(from_lane + "\t" + to);
  return it == from_lane_.end() ? kNone : it->second;
}

int JunctionLogic::LaneIndex(const std::string& lane) const {
  auto it = lane_index_.find(lane);
  return it == lane_index_.end() ? -1 : it->second;
}

int JunctionLogic::MovementOfLane(const std::string& lane, double* offset) const {
  auto it = lane_movement_.find(lane);
  if (it == lane_movement_.end()) return -1;
  if (offset != nullptr) *offset = it->second.second;
  return it->second.first;
}

double JunctionLogic::LaneLength(const std::string& lane) const {
  auto it = lane_length_.find(lane);
  return it == lane_length_.end() ? -1.0 : it->second;
}

double JunctionLogic::EdgeLength(const std::string& edge) const {
  auto it = edge_length_.find(edge);
  return it == edge_length_.end() ? -1.0 : it->second;
}

bool JunctionLogic::AreFoes(int a, int b) const {
  if (a < 0 || b < 0 || a >= static_cast<int>(movements_.size()) ||
      b >= static_cast<int>(movements_.size()))
    return false;
  const Movement& ma = movements_[a];
  const Movement& mb = movements_[b];
  if (ma.junction != mb.junction) return false;
  auto it = foes_.find(ma.junction);
  if (it == foes_.end() || ma.link_index < 0 ||
      ma.link_index >= static_cast<int>(it->second.size()))
    return false;
  return Bit(it->second[ma.link_index], mb.link_index);
}

}  // namespace mtc::worker
