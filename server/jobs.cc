// The job lifecycle: starting the oldest queued job once its members exist
// (train: scenarios, fine-tune seed, periodic-evaluation state restored;
// eval: its task plan, results already stored counted done), ending the
// running job (FinishJob), and an eval job's report. One thread, the Server's.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <set>

#include "common/file_util.h"
#include "report/eval_report.h"
#include "server/jobs.h"

namespace mtc::server {

using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;

void JobManager::Schedule() {
  if (!log_.Retry()) return;  // nothing is scheduled while the store cannot be written
  if (!running()) StartNextJob();
  if (train_) ScheduleTrain();
  if (eval_) ScheduleEval();
}

void JobManager::StartNextJob() {
  for (auto& job : store_->ActiveJobs()) {
    if (job.state() != mtc::v1::JOB_STATE_QUEUED && job.state() != mtc::v1::JOB_STATE_RUNNING) {
      continue;
    }
    // Jobs start, strictly oldest first, once the members they need exist:
    // a train job a learner and a worker, an eval job a worker.
    if (!Scheduler::CanStart(job.kind(), members_.all())) break;
    auto st = StartJob(job);
    bool resumed = job.started_unix_ms() != 0;
    job.set_state(st.ok() ? mtc::v1::JOB_STATE_RUNNING : mtc::v1::JOB_STATE_FAILED);
    if (!resumed) job.set_started_unix_ms(transport::NowUnixMs());
    if (!st.ok()) {
      job.set_reason(st.message());
      job.set_finished_unix_ms(transport::NowUnixMs());
    }
    if (auto w = store_->UpdateJob(job); !w.ok()) {
      if (!st.ok()) log_.KeepFinal(job);
      log_.StoreFailed("the state of " + job.job_id(), w);
    }
    if (!st.ok()) {
      log_.Event(job.job_id(), "job failed: " + st.message());
      continue;
    }
    log_.Event(job.job_id(), resumed ? "job resumed" : "job started");
    break;
  }
}

Status JobManager::StartJob(mtc::v1::JobStatus& job) {
  JobRun base;
  base.job_id = job.job_id();
  base.started = Clock::now();
  // A resumed job keeps its wall-clock budget: time counts from its first
  // start (server downtime included), so restarts cannot stretch it.
  if (job.started_unix_ms() > 0 && job.started_unix_ms() <= transport::NowUnixMs()) {
    base.started -= std::chrono::milliseconds(transport::NowUnixMs() - job.started_unix_ms());
  }
  std::error_code ec;
  fs::create_directories(artifacts_.Dir(job.job_id()), ec);
  if (ec) return Unavailable("cannot create artifact dir: " + ec.message());
  return job.kind() == "train" ? StartTrain(job, std::move(base)) : StartEval(job, std::move(base));
}

Status JobManager::StartTrain(const mtc::v1::JobStatus& job, JobRun base) {
  TrainRun run;
  static_cast<JobRun&>(run) = std::move(base);
  auto sc = resolver_(job.train().scenarios());
  if (!sc.ok()) return sc.status();
  run.scenarios = std::move(sc).value();
  for (const auto& s : run.scenarios) {
    auto ref = content_.Scenario(s.id, s.dir);
    if (!ref.ok()) return Status(ref.status().code(), "scenario " + s.id + ": " + ref.status().message());
    run.scenario_refs.push_back(std::move(ref).value());
  }
  if (!job.train().init_from().empty()) {
    // A fine-tune: the learner resumes from a copy of the earlier job's
    // checkpoint in this job's own directory (or from this job's own
    // newer one after a restart).
    std::string source;
    auto cp = artifacts_.InitCheckpoint(job.train().init_from(), &source);
    if (!cp.ok()) return cp.status();
    auto seeded = artifacts_.SeedCheckpoint(job.job_id(), source);
    if (!seeded.ok()) return seeded.status();
    log_.Event(job.job_id(), "fine-tune: starts from " + job.train().init_from() + " at update " +
                                 std::to_string(cp->updates()) + " (" + source + ")");
  }
  if (job.train().eval_every_updates() > 0) {
    auto ev = resolver_(PeriodicSelector(job.train()));
    if (!ev.ok()) return Status(ev.status().code(), "eval_scenarios: " + ev.status().message());
    run.periodic.set_scenarios(Spread(std::move(ev).value(), kMaxPeriodicScenarios));
    // A resumed job keeps the best score of the evaluations already stored.
    run.periodic.Restore(store_->Results(run.job_id));
  }
  train_ = std::move(run);
  return Status::Ok();
}

Status JobManager::StartEval(const mtc::v1::JobStatus& job, JobRun base) {
  EvalRun run;
  static_cast<JobRun&>(run) = std::move(base);
  const mtc::v1::EvalSpec& spec = job.eval();
  mtc::v1::ScenarioSelector sel = spec.scenarios();
  if (sel.ids_size() == 0 && sel.split().empty()) sel.set_split("test");
  auto sc = resolver_(sel);
  if (!sc.ok()) return sc.status();
  // Each method resolved (and its policy file read) once.
  std::vector<ResolvedPolicy> policies;
  std::vector<std::string> paths;
  for (const auto& method : spec.methods()) {
    auto policy = artifacts_.ResolvePolicy(method);
    if (!policy.ok()) return policy.status();
    paths.push_back(policy->path);
    policies.push_back(std::move(policy).value());
  }
  // Baselines run under the same rule set as the policies: when the spec
  // names none, the first policy's recorded rules (else the default, mtc).
  mtc::v1::EnvConfig env = spec.env();
  if (env.rules().empty()) {
    for (const auto& p : policies) {
      if (!p.record.rules().empty()) {
        env.set_rules(p.record.rules());
        break;
      }
    }
  }
  AddTasks(EvalJobTasks(spec, *sc, paths, env), &run.tasks);
  // Results already stored (a restarted server) count as done.
  std::set<std::string> stored;
  for (auto& k : store_->ResultKeys(job.job_id())) stored.insert(k);
  for (auto& t : run.tasks) t.done = stored.count(t.task.task_key()) > 0;
  eval_ = std::move(run);
  return Status::Ok();
}

void JobManager::WithdrawAll() {
  const JobRun* r = running();
  if (!r) return;
  for (auto& [id, m] : members_.all()) {
    if (m.assignment && m.assignment->job_id() == r->job_id) m.assignment.reset();
  }
}

void JobManager::FinishJob(mtc::v1::JobState state, const std::string& reason) {
  if (!running()) return;
  std::string job_id = running()->job_id;
  WithdrawAll();
  train_.reset();
  eval_.reset();
  auto job = store_->GetJob(job_id);
  if (!job.ok()) return;
  job->set_state(state);
  job->set_reason(reason);
  job->set_finished_unix_ms(transport::NowUnixMs());
  if (auto d = log_.RowsDropped(job_id)) job->set_metrics_rows_dropped(*d);
  if (state == mtc::v1::JOB_STATE_SUCCEEDED) job->set_progress(1.0);
  log_.StoreFinal(*job);
  // "job succeeded", not the enum's name.
  std::string dropped;
  if (job->metrics_rows_dropped() > 0) {
    dropped =
        " (metrics.csv: " + std::to_string(job->metrics_rows_dropped()) + " rows not written)";
  }
  log_.Event(job_id, "job " + StateWord(state) + (reason.empty() ? "" : ": " + reason) + dropped);
}

void JobManager::CompleteEval() {
  mtc::v1::EvalReport report;
  report.set_job_id(eval_->job_id);
  for (auto& m : store_->Results(eval_->job_id)) *report.add_episodes() = std::move(m);
  FillRows(&report);
  std::string dir = artifacts_.Dir(eval_->job_id);
  std::string pb = (fs::path(dir) / "report.pb").string();
  std::string md = (fs::path(dir) / "report.md").string();
  auto st = WriteFileAtomic(pb, report.SerializeAsString());
  if (st.ok()) st = WriteFileAtomic(md, FormatMarkdown(report, true));
  if (!st.ok()) return FinishJob(mtc::v1::JOB_STATE_FAILED, "cannot write report: " + st.message());
  if (auto w = store_->PutArtifact(eval_->job_id, "report", md); !w.ok()) {
    log_.StoreFailed("the report artifact of " + eval_->job_id, w);
  }
  FinishEval(report);
}

void JobManager::FinishEval(const mtc::v1::EvalReport& report) {
  size_t failed = 0;
  std::string first_error, which;
  for (const auto& e : report.episodes()) {
    if (!e.failed()) continue;
    if (first_error.empty()) first_error = e.scenario_id() + ": " + e.error();
    // The missing episodes by name (the first few): scenario, method, RV share, seed.
    if (++failed <= 5) {
      char pen[16];
      std::snprintf(pen, sizeof(pen), "%.0f", e.penetration() * 100);
      which += std::string(which.empty() ? "" : ", ") + e.scenario_id() + " " + e.method() + " " +
               pen + "% seed " + std::to_string(e.seed());
    }
  }
  if (failed > 5) which += ", ...";
  // An evaluation is a result only when most of its episodes ran: more than
  // half failed (all, when a worker cannot read its scenarios) is a failure.
  if (failed > 0 && 2 * failed > static_cast<size_t>(report.episodes_size())) {
    return FinishJob(mtc::v1::JOB_STATE_FAILED,
                     std::to_string(failed) + " of " + std::to_string(report.episodes_size()) +
                         " episodes failed (more than half); first: " + Printable(first_error));
  }
  // Otherwise it succeeds saying which episodes are missing; every table
  // of its results shows episodes n/N per cell.
  FinishJob(mtc::v1::JOB_STATE_SUCCEEDED,
            failed ? std::to_string(failed) + " of " + std::to_string(report.episodes_size()) +
                         " episodes failed, left out of the means (tables show episodes n/N): " +
                         Printable(which) + "; first error: " + Printable(first_error)
                   : "");
}

uint64_t JobManager::JobEnvSteps() const {
  if (!train_) return 0;
  uint64_t n = train_->env_steps_done;
  for (const auto& [id, m] : members_.all()) {
    if (m.assignment && m.assignment->job_id() == train_->job_id) n += m.env_steps;
  }
  return n;
}

}  // namespace mtc::server
