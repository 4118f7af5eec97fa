// `mtc list`, `mtc status JOB [--details]` and `mtc cancel JOB`.
#include <iostream>

#include "client/commands.h"
#include "common/proto_json.h"

namespace mtc::cli {

namespace {

// `mtc status JOB`: the job line, then its times, spec, artifacts (name and
// size, asked with an offset past the end: no bytes are sent) and its last
// periodic evaluation.
void PrintJobDetails(Client& client, const mtc::v1::JobStatus& j) {
  std::cout << "  created   " << Time(j.created_unix_ms()) << "\n"
            << "  started   " << Time(j.started_unix_ms()) << "\n"
            << "  finished  " << Time(j.finished_unix_ms()) << "\n";
  if (j.started_unix_ms() > 0) {
    const int64_t end = j.finished_unix_ms() > 0 ? j.finished_unix_ms() : mtc::transport::NowUnixMs();
    std::cout << "  ran       " << Duration(static_cast<double>(end - j.started_unix_ms()) / 1000.0)
              << (j.finished_unix_ms() > 0 ? "" : " so far") << "\n";
  }
  std::string spec = j.has_train() ? mtc::ToJson(j.train(), {.pretty = false, .proto_names = true})
                                   : mtc::ToJson(j.eval(), {.pretty = false, .proto_names = true});
  if (spec.size() > 600) spec = spec.substr(0, 600) + "...";
  std::cout << "  spec      " << Safe(spec) << "\n";
  std::string have;
  for (const char* name : {"policy", "best", "checkpoint", "metrics", "report"}) {
    mtc::v1::DownloadArtifact q;
    q.set_job_id(j.job_id());
    q.set_name(name);
    q.set_offset(uint64_t{1} << 62);
    mtc::v1::DownloadArtifactReply reply;
    if (client.Call(q, &reply, 5s).ok()) {
      have += std::string(have.empty() ? "" : ", ") + name + " (" +
              std::to_string(reply.total_size()) + " B)";
    }
  }
  std::cout << "  artifacts " << (have.empty() ? "none yet" : have) << "\n";
  if (!j.has_train()) return;
  std::string last_eval;
  uint64_t after = 0;
  for (int page = 0; page < 10000; ++page) {
    mtc::v1::WatchJobReply reply;
    if (!WatchPage(client, j.job_id(), after, &reply, 10s).ok() || reply.events().empty()) break;
    for (const auto& e : reply.events()) {
      after = e.seq();
      if (e.message().rfind("periodic evaluation at ", 0) == 0) last_eval = e.message();
    }
  }
  std::cout << "  last eval " << (last_eval.empty() ? "none yet" : Safe(last_eval)) << "\n";
}

}  // namespace

int List(Client& client, uint32_t limit) {
  mtc::v1::ListJobs q;
  q.set_limit(limit);
  mtc::v1::ListJobsReply reply;
  if (auto st = client.Call(q, &reply); !st.ok()) return ExitFor(st);
  for (const auto& j : reply.jobs()) PrintJob(j);
  return 0;
}

int ShowStatus(Client& client, const std::string& job_id, bool details) {
  mtc::v1::GetJob q;
  q.set_job_id(job_id);
  mtc::v1::JobStatus reply;
  if (auto st = client.Call(q, &reply); !st.ok()) return ExitFor(st);
  PrintJob(reply);
  if (details) PrintJobDetails(client, reply);
  return 0;
}

int Cancel(Client& client, const std::string& job_id) {
  mtc::v1::CancelJob q;
  q.set_job_id(job_id);
  mtc::v1::JobStatus reply;
  if (auto st = client.Call(q, &reply); !st.ok()) return ExitFor(st);
  PrintJob(reply);
  return 0;
}

}  // namespace mtc::cli
