// mtc-fuzz-seeds OUT: writes the seed corpora of the fuzz targets into
// OUT/<target>/ (envelope, server, learner, worker), made from real
// messages of each protocol in the frame format of fuzz/fuzz_frames.h.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "common/transport.h"
#include "fuzz/fuzz_frames.h"
#include "learner/learner_service.h"
#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/jobs.pb.h"

namespace {
namespace fs = std::filesystem;
using mtc::fuzz::Frame;
using mtc::transport::Encode;

constexpr uint8_t kClient = 0, kCluster = 1, kSchedule = 0x80;

void Write(const fs::path& dir, int n, const std::string& bytes) {
  fs::create_directories(dir);
  std::ofstream(dir / ("seed-" + std::to_string(n)), std::ios::binary) << bytes;
}

mtc::v1::SubmitJob TrainJob() {
  mtc::v1::SubmitJob s;
  auto* t = s.mutable_train();
  t->add_penetrations(1.0);
  t->set_max_updates(10);
  t->set_workers(1);
  t->mutable_sac()->add_hidden(8);
  return s;
}
mtc::v1::SubmitJob EvalJob() {
  mtc::v1::SubmitJob s;
  auto* e = s.mutable_eval();
  e->add_methods("notl");
  e->add_methods("tl");
  e->add_penetrations(0.5);
  e->set_repeats(2);
  e->set_horizon_steps(10);
  return s;
}
mtc::v1::Register Reg(const std::string& id, mtc::v1::MemberRole role) {
  mtc::v1::Register r;
  r.set_member_id(id);
  r.set_role(role);
  r.set_host("fuzz");
  r.set_pid(1);
  return r;
}
mtc::v1::Heartbeat Beat(const std::string& id, const std::string& job = "") {
  mtc::v1::Heartbeat h;
  h.set_member_id(id);
  h.set_job_id(job);
  h.set_state(job.empty() ? "idle" : "running");
  return h;
}
mtc::v1::TransitionBatch Batch(int n, int obs_dim) {
  mtc::v1::TransitionBatch b;
  b.set_worker_id("w1");
  b.set_policy_version(1);
  b.set_obs_dim(obs_dim);
  b.set_act_dim(1);
  for (int i = 0; i < n; ++i) {
    for (int k = 0; k < obs_dim; ++k) {
      b.add_obs(0.01f * (i + k));
      b.add_next_obs(0.02f * (i + k));
    }
    b.add_action(0.1f * i);
    b.add_reward(1.0f - 0.1f * i);
    b.add_done(i == n - 1);
    b.add_truncated(false);
  }
  return b;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: mtc-fuzz-seeds OUT_DIR\n");
    return 2;
  }
  const fs::path out = argv[1];
  // Valid policy weights (obs 60) from a real learner's initial actor.
  zmq::context_t ctx(1);
  mtc::learner::LearnerServiceOptions lo;
  lo.config.set_obs_dim(60);
  lo.config.set_act_dim(1);
  lo.config.add_hidden(8);
  lo.config.set_batch_size(4);
  lo.config.set_replay_capacity(64);
  lo.config.set_min_replay(8);
  auto learner = mtc::learner::LearnerService::Create(ctx, lo);
  if (!learner.ok()) {
    std::fprintf(stderr, "%s\n", learner.status().ToString().c_str());
    return 1;
  }
  (*learner)->PublishNow();
  const mtc::v1::PolicyWeights weights = (*learner)->current_weights();

  // envelope: one message of each protocol, and an error envelope.
  std::vector<std::string> env = {
      Encode(TrainJob(), 1, "mtc-cli"),
      Encode(EvalJob(), 2, "mtc-cli"),
      Encode(Reg("w1", mtc::v1::MEMBER_ROLE_WORKER), 3, "w1"),
      Encode(Beat("w1", "job-1"), 4, "w1"),
      Encode(Batch(2, 60), 5, "w1"),
      Encode(weights, 6, "learner"),
      mtc::transport::EncodeError(mtc::v1::ERROR_CODE_NOT_FOUND, "no such job", 7)};
  for (size_t i = 0; i < env.size(); ++i) Write(out / "envelope", static_cast<int>(i), env[i]);

  // server: whole conversations.
  auto get = [](const std::string& job) {
    mtc::v1::GetJob g;
    g.set_job_id(job);
    return g;
  };
  mtc::v1::WatchJob watch;
  watch.set_job_id("job-1");
  mtc::v1::CancelJob cancel;
  cancel.set_job_id("job-1");
  mtc::v1::GetResults results;
  results.set_job_id("job-1");
  mtc::v1::DownloadArtifact download;
  download.set_job_id("job-1");
  download.set_name("policy");
  mtc::v1::ListJobs list;
  list.set_limit(10);
  mtc::v1::EvalResult result;
  result.set_member_id("w1");
  result.set_job_id("job-1");
  result.set_task_key("t0");
  result.mutable_metrics()->set_scenario_id("i1-1000");
  result.mutable_metrics()->set_method("notl");
  mtc::v1::LearnerReady ready;
  ready.set_member_id("l1");
  ready.set_job_id("job-1");
  ready.mutable_endpoints()->set_transitions("tcp://127.0.0.1:1");
  ready.mutable_endpoints()->set_weights_pub("tcp://127.0.0.1:2");
  ready.mutable_endpoints()->set_weights_snapshot("tcp://127.0.0.1:3");
  mtc::v1::LearnerProgress lp;
  lp.set_member_id("l1");
  lp.set_job_id("job-1");
  lp.mutable_metrics()->set_updates(5);
  mtc::v1::WorkerProgress wp;
  wp.set_member_id("w1");
  wp.set_job_id("job-1");
  wp.set_env_steps(100);
  wp.set_episodes(1);
  mtc::v1::Release rel;
  rel.set_member_id("w1");
  rel.set_job_id("job-1");
  // Content over the cluster API (issue 18).
  mtc::v1::FetchContent fetch;
  fetch.set_member_id("w1");
  fetch.set_job_id("job-1");
  fetch.set_kind("scenario");
  fetch.set_id("i1-1000");
  fetch.set_file("net.net.xml");
  fetch.set_max_bytes(1 << 20);
  mtc::v1::UploadArtifact up;
  up.set_member_id("l1");
  up.set_job_id("job-1");
  up.set_name("policy.pb");
  up.set_data("0123456789");
  up.set_total_size(10);
  up.set_sha256("84d89877f0d4041efb6bf91a16f0248f2fd573e6af05c19f96bedb9f882f7882");
  mtc::v1::Heartbeat light = Beat("w1", "job-1");
  light.set_have_scenarios_of("a1");
  std::vector<std::vector<Frame>> server = {
      {{kClient, Encode(EvalJob(), 1)},
       {kCluster, Encode(Reg("w1", mtc::v1::MEMBER_ROLE_WORKER), 2)},
       {kCluster | kSchedule, Encode(Beat("w1"), 3)},
       {kCluster, Encode(Beat("w1", "job-1"), 4)},
       {kCluster, Encode(result, 5)},
       {kCluster | kSchedule, Encode(rel, 6)},
       {kClient, Encode(results, 7)},
       {kClient, Encode(watch, 8)}},
      {{kClient, Encode(TrainJob(), 1)},
       {kCluster, Encode(Reg("l1", mtc::v1::MEMBER_ROLE_LEARNER), 2)},
       {kCluster | 2, Encode(Reg("w1", mtc::v1::MEMBER_ROLE_WORKER), 3)},
       {kCluster | kSchedule, Encode(Beat("l1"), 4)},
       {kCluster, Encode(ready, 5)},
       {kCluster | 2 | kSchedule, Encode(Beat("w1"), 6)},
       {kCluster | 2, Encode(wp, 7)},
       {kCluster, Encode(lp, 8)},
       {kClient, Encode(cancel, 9)},
       {kClient, Encode(download, 10)}},
      {{kClient, Encode(EvalJob(), 1)},
       {kCluster, Encode(Reg("w1", mtc::v1::MEMBER_ROLE_WORKER), 2)},
       {kCluster | kSchedule, Encode(Beat("w1"), 3)},
       {kCluster, Encode(fetch, 4)},
       {kCluster, Encode(light, 5)}},
      {{kClient, Encode(TrainJob(), 1)},
       {kCluster, Encode(Reg("l1", mtc::v1::MEMBER_ROLE_LEARNER), 2)},
       {kCluster | kSchedule, Encode(Beat("l1"), 3)},
       {kCluster, Encode(up, 4)},
       {kCluster, Encode(lp, 5)}},
      {{kClient, Encode(list, 1)},
       {kClient, Encode(get("job-1"), 2)},
       {kClient, Encode(EvalJob(), 3)},
       {kClient, Encode(get("job-1"), 4)},
       {kClient, Encode(cancel, 5)},
       {kClient, Encode(watch, 6)}},
  };
  for (size_t i = 0; i < server.size(); ++i)
    Write(out / "server", static_cast<int>(i), mtc::fuzz::JoinFrames(server[i]));

  // learner: batches (obs 4) and snapshot requests.
  mtc::v1::WeightsRequest wr;
  wr.set_have_version(0);
  std::vector<std::vector<Frame>> learner_seeds = {
      {{0, Encode(Batch(8, 4), 1, "w1")}, {1, Encode(wr, 2, "w1")}, {0, Encode(Batch(4, 4), 3)}},
      {{1, Encode(wr, 1)},
       {0, Encode(Batch(3, 4), 2)},
       {0, Encode(Batch(8, 4), 3)},
       {0, Encode(Batch(8, 4), 4)},
       {1, Encode(wr, 5)}},
  };
  for (size_t i = 0; i < learner_seeds.size(); ++i)
    Write(out / "learner", static_cast<int>(i), mtc::fuzz::JoinFrames(learner_seeds[i]));

  // worker: weights, assignments, replies.
  mtc::v1::Assignment train;
  train.set_job_id("job-1");
  train.set_assignment_id("a1");
  train.mutable_train()->mutable_spec()->add_penetrations(1.0);
  train.mutable_train()->mutable_spec()->mutable_env()->set_step_length_s(1.0);
  train.mutable_train()->add_scenario_dirs("/nonexistent");
  *train.mutable_train()->mutable_learner() = ready.endpoints();
  mtc::v1::Assignment eval;
  eval.set_job_id("job-2");
  eval.set_assignment_id("a2");
  auto* task = eval.mutable_eval()->add_tasks();
  task->set_scenario_id("i1-1000");
  task->set_method("notl");
  task->set_horizon_steps(10);
  mtc::v1::HeartbeatReply hb;
  *hb.mutable_assignment() = train;
  std::vector<std::vector<Frame>> worker = {
      {{0, Encode(weights, 1, "learner")}, {8 * 3, Encode(weights, 2, "learner")}},
      {{1, Encode(train, 1)}, {1, Encode(eval, 2)}, {2, Encode(hb, 3)}},
  };
  for (size_t i = 0; i < worker.size(); ++i)
    Write(out / "worker", static_cast<int>(i), mtc::fuzz::JoinFrames(worker[i]));
  std::printf("seeds written to %s\n", out.c_str());
  return 0;
}
