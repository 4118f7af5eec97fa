#include "cluster/member_agent.h"

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <google/protobuf/descriptor.h>
#include <google/protobuf/message.h>

#include <fstream>
#include <cstdio>
#include <memory>
#include <random>

#include "common/version.h"

namespace mtc::cluster {

using namespace std::chrono_literals;

namespace {
// Rewrites the health file (see MemberOptions::health_file); a failure is
// logged once, the member goes on.
void TouchHealthFile(const std::string& path, bool* warned) {
  std::ofstream out(path, std::ios::trunc);
  out << std::chrono::duration_cast<std::chrono::seconds>(
             std::chrono::system_clock::now().time_since_epoch())
             .count()
      << "\n";
  if (!out && !*warned) {
    spdlog::warn("cannot write health file {}", path);
    *warned = true;
  }
}

// host:pid:role:random. The random part: containers on the host network
// share the host name and each is pid 1, and the server refuses a second
// live member of the same id.
std::string DefaultMemberId(mtc::v1::MemberRole role) {
  char host[256] = {0};
  gethostname(host, sizeof(host) - 1);
  std::random_device rd;
  char suffix[9];
  std::snprintf(suffix, sizeof(suffix), "%08x", rd());
  return std::string(host) + ":" + std::to_string(getpid()) + ":" +
         (role == mtc::v1::MEMBER_ROLE_LEARNER ? "learner" : "worker") + ":" + suffix;
}
}  // namespace

bool WorkContext::cancelled() const {
  return agent_->stopping_ || (agent_->stop_ && *agent_->stop_) ||
         !agent_->IsCurrent(assignment_id_);
}

Status WorkContext::Report(const google::protobuf::Message& report) {
  mtc::v1::Ack ack;
  return Call(report, &ack);
}

Status WorkContext::Call(const google::protobuf::Message& report,
                         google::protobuf::Message* reply) {
  // Every report names its member and the assignment it belongs to (the
  // server accepts reports only for the sender's current assignment): fill
  // them in where the work function left them empty.
  std::unique_ptr<google::protobuf::Message> copy(report.New());
  copy->CopyFrom(report);
  const auto* desc = copy->GetDescriptor();
  const auto* refl = copy->GetReflection();
  auto fill = [&](const char* name, const std::string& value) {
    const auto* f = desc->FindFieldByName(name);
    if (f && f->type() == google::protobuf::FieldDescriptor::TYPE_STRING && !f->is_repeated() &&
        refl->GetString(*copy, f).empty()) {
      refl->SetString(copy.get(), f, value);
    }
  };
  fill("member_id", agent_->options_.member_id);
  fill("assignment_id", assignment_id_);
  agent_->client_.set_session(agent_->session());
  return agent_->client_.Call(*copy, reply, agent_->options_.request_timeout);
}

const std::string& WorkContext::member_id() const { return agent_->options_.member_id; }

std::optional<mtc::v1::Assignment> WorkContext::Latest() const {
  std::lock_guard<std::mutex> lock(agent_->mu_);
  if (agent_->latest_ && agent_->latest_->assignment_id() == assignment_id_) {
    return agent_->latest_;
  }
  return std::nullopt;
}

MemberAgent::MemberAgent(zmq::context_t& ctx, MemberOptions options)
    : ctx_(ctx),
      options_([&] {
        if (options.member_id.empty()) options.member_id = DefaultMemberId(options.role);
        return options;
      }()),
      client_(ctx, options_.server, options_.member_id, options_.security) {}

MemberAgent::~MemberAgent() {
  stopping_ = true;
  if (heartbeat_.joinable()) heartbeat_.join();
}

std::string MemberAgent::session() const {
  std::lock_guard<std::mutex> lock(mu_);
  return session_;
}

bool MemberAgent::IsCurrent(const std::string& assignment_id) const {
  std::lock_guard<std::mutex> lock(mu_);
  return latest_.has_value() && latest_->assignment_id() == assignment_id;
}

Status MemberAgent::Register(transport::RequestClient& client) {
  mtc::v1::Register reg;
  reg.set_role(options_.role);
  reg.set_member_id(options_.member_id);
  char host[256] = {0};
  gethostname(host, sizeof(host) - 1);
  reg.set_host(host);
  reg.set_pid(static_cast<uint32_t>(getpid()));
  reg.set_version(kVersion);
  mtc::v1::RegisterReply reply;
  MTC_RETURN_IF_ERROR(client.Call(reg, &reply, options_.request_timeout));
  if (reply.heartbeat_interval_ms() > 0) interval_ms_ = reply.heartbeat_interval_ms();
  client.set_session(reply.session());
  std::lock_guard<std::mutex> lock(mu_);
  if (!incarnation_.empty() && incarnation_ != reply.incarnation()) {
    spdlog::warn("member {}: server {} restarted (incarnation {} -> {}); its earlier "
                 "assignments are void",
                 options_.member_id, options_.server, incarnation_, reply.incarnation());
  }
  session_ = reply.session();
  incarnation_ = reply.incarnation();
  return Status::Ok();
}

void MemberAgent::HeartbeatLoop() {
  transport::RequestClient client(ctx_, options_.server, options_.member_id, options_.security);
  bool registered = false;
  bool health_warned = false;
  int register_failures = 0;
  auto backoff = 100ms;
  while (!stopping_ && !(stop_ && *stop_)) {
    if (!registered) {
      auto st = Register(client);
      if (!st.ok()) {
        // A refused CURVE handshake repeats forever: say why once, loudly.
        if (++register_failures == 3) {
          spdlog::warn("register with {} failed 3 times, retrying: {}", options_.server,
                       st.ToString());
        }
        spdlog::debug("register with {} failed: {}", options_.server, st.ToString());
        std::this_thread::sleep_for(backoff);
        backoff = std::min(backoff * 2, std::chrono::milliseconds(5000));
        continue;
      }
      spdlog::info("member {} registered with {}", options_.member_id, options_.server);
      registered = true;
      register_failures = 0;
      backoff = 100ms;
    }
    mtc::v1::Heartbeat hb;
    hb.set_member_id(options_.member_id);
    {
      std::lock_guard<std::mutex> lock(mu_);
      hb.set_job_id(running_job_);
    }
    hb.set_state(hb.job_id().empty() ? "idle" : "running");
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (latest_ && latest_->has_train()) hb.set_have_scenarios_of(latest_->assignment_id());
    }
    mtc::v1::HeartbeatReply reply;
    auto st = client.Call(hb, &reply, options_.request_timeout);
    if (!st.ok()) {
      // Server gone or restarting: keep the current assignment, retry.
      spdlog::debug("heartbeat to {} failed: {}", options_.server, st.ToString());
    } else if (reply.unknown_member()) {
      registered = false;
      continue;
    } else {
      if (!options_.health_file.empty()) TouchHealthFile(options_.health_file, &health_warned);
      std::lock_guard<std::mutex> lock(mu_);
      if (reply.has_assignment() && !reply.assignment().assignment_id().empty()) {
        mtc::v1::Assignment a = reply.assignment();
        if (a.has_train() && a.train().scenarios_omitted()) {
          // The lists this member holds (it named their assignment).
          if (latest_ && latest_->assignment_id() == a.assignment_id() && latest_->has_train()) {
            *a.mutable_train()->mutable_scenarios() = latest_->train().scenarios();
            *a.mutable_train()->mutable_scenario_dirs() = latest_->train().scenario_dirs();
            a.mutable_train()->set_scenarios_omitted(false);
            latest_ = std::move(a);
          }
          // else: not ours to complete; the next heartbeat asks for all.
        } else {
          latest_ = std::move(a);
        }
      } else {
        latest_.reset();
      }
    }
    auto interval = std::chrono::milliseconds(interval_ms_.load());
    for (auto slept = 0ms; slept < interval && !stopping_ && !(stop_ && *stop_); slept += 20ms) {
      std::this_thread::sleep_for(20ms);
    }
  }
}

Status MemberAgent::Run(const WorkFn& work, const std::atomic<bool>* stop) {
  stop_ = stop;
  heartbeat_ = std::thread([this] { HeartbeatLoop(); });
  std::string last_done;
  while (!(stop && *stop)) {
    std::optional<mtc::v1::Assignment> next;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (latest_ && latest_->assignment_id() != last_done) next = latest_;
    }
    if (!next) {
      std::this_thread::sleep_for(20ms);
      continue;
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      running_job_ = next->job_id();
    }
    spdlog::info("member {}: starting assignment {} of {}", options_.member_id,
                 next->assignment_id(), next->job_id());
    WorkContext ctx(this, next->assignment_id());
    Status result = work(*next, ctx);
    ++assignments_run_;
    last_done = next->assignment_id();
    {
      std::lock_guard<std::mutex> lock(mu_);
      running_job_.clear();
    }
    mtc::v1::Release rel;
    rel.set_member_id(options_.member_id);
    rel.set_job_id(next->job_id());
    rel.set_assignment_id(next->assignment_id());
    rel.set_failed(!result.ok());
    rel.set_reason(result.ok() ? "" : result.ToString());
    if (!result.ok())
      spdlog::warn("assignment {} failed: {}", next->assignment_id(), result.ToString());
    mtc::v1::Ack ack;
    for (int attempt = 0; attempt < 5 && !(stop && *stop); ++attempt) {
      client_.set_session(session());
      if (client_.Call(rel, &ack, options_.request_timeout).ok()) break;
    }
  }
  stopping_ = true;
  if (heartbeat_.joinable()) heartbeat_.join();
  return Status::Ok();
}

}  // namespace mtc::cluster
