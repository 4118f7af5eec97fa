#include "server/periodic_eval.h"

#include <algorithm>
#include <cstdlib>
#include <map>

#include "report/eval_report.h"
#include "server/model_selection.h"

namespace mtc::server {

std::optional<mtc::v1::EvalRow> TlReference(const std::vector<mtc::v1::EpisodeMetrics>& results) {
  std::vector<mtc::v1::EpisodeMetrics> tl;
  for (const auto& m : results) {
    if (m.method() == kPeriodicTlMethod) tl.push_back(m);
  }
  for (const auto& r : AggregateRows(tl)) {
    if (r.subset() == "all" && r.episodes() > 0) return r;
  }
  return std::nullopt;
}

void PeriodicEval::Restore(const std::vector<mtc::v1::EpisodeMetrics>& results) {
  std::map<std::string, std::vector<mtc::v1::EpisodeMetrics>> by_method;
  for (const auto& m : results) by_method[m.method()].push_back(m);
  const auto tl = TlReference(by_method[kPeriodicTlMethod]);
  by_method.erase(kPeriodicTlMethod);
  for (const auto& [method, eps] : by_method) {
    for (const auto& row : AggregateRows(eps)) {
      if (row.subset() != "all" || row.episodes() == 0) continue;
      const auto at = method.rfind('@');
      if (at != std::string::npos) {
        evaluated_updates_ = std::max<uint64_t>(
            evaluated_updates_, std::strtoull(method.c_str() + at + 1, nullptr, 10));
      }
      const int tier = SnapshotTier(row, tl ? &*tl : nullptr);
      if (Better(tier, row)) SetBest(tier, row);
    }
  }
}

bool PeriodicEval::Offer(const std::string& snapshot) {
  if (snapshot.empty() || snapshot == newest_snapshot_ || !on()) return false;
  newest_snapshot_ = snapshot;
  newest_snapshot_updates_ = SnapshotUpdates(snapshot);
  return true;
}

void PeriodicEval::OfferFinal(const std::string& policy, uint64_t updates) {
  if (updates <= newest_snapshot_updates_) return;
  newest_snapshot_ = policy;
  newest_snapshot_updates_ = updates;
}

bool PeriodicEval::Due() const {
  return tasks_.empty() && !newest_snapshot_.empty() &&
         newest_snapshot_updates_ > evaluated_updates_;
}

void PeriodicEval::Start(const mtc::v1::TrainSpec& spec, bool with_tl) {
  updates_ = newest_snapshot_updates_;
  policy_ = newest_snapshot_;
  AddTasks(PeriodicTasks(spec, scenarios_, updates_, policy_), &tasks_);
  if (!tl_reference_started_) {
    tl_reference_started_ = true;
    if (with_tl) AddTasks(PeriodicTlTasks(spec, scenarios_), &tasks_);
  }
}

PeriodicEval::Verdict PeriodicEval::Finish(const std::vector<mtc::v1::EpisodeMetrics>& results) {
  Verdict v;
  v.updates = updates_;
  v.policy = policy_;
  std::vector<mtc::v1::EpisodeMetrics> eps;
  const std::string label = "policy@" + std::to_string(updates_);
  for (const auto& m : results) {
    if (m.method() == label) eps.push_back(m);
  }
  v.episodes = eps.size();
  tasks_.clear();
  evaluated_updates_ = std::max(evaluated_updates_, updates_);
  for (const auto& r : AggregateRows(eps)) {
    if (r.subset() == "all" && r.episodes() > 0) v.all = r;
  }
  if (!v.all) return v;
  // TL on the same scenarios: the bar a snapshot must meet.
  v.tl = TlReference(results);
  v.tier = SnapshotTier(*v.all, v.tl ? &*v.tl : nullptr);
  v.better = Better(v.tier, *v.all);
  return v;
}

void PeriodicEval::Keep(const Verdict& v) {
  if (v.all) SetBest(v.tier, *v.all);
}

bool PeriodicEval::Better(int tier, const mtc::v1::EvalRow& row) const {
  return BetterSnapshot(tier, row, has_best_, best_tier_, best_throughput_, best_wait_,
                        best_collisions_);
}

void PeriodicEval::SetBest(int tier, const mtc::v1::EvalRow& row) {
  has_best_ = true;
  best_tier_ = tier;
  best_collisions_ = row.collisions_per_1000();
  best_throughput_ = row.throughput_rate_e3();
  best_wait_ = row.avg_wait_s();
}

}  // namespace mtc::server
