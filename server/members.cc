#include "server/members.h"

#include <random>

namespace mtc::server {

std::string RandomHex(size_t bytes) {
  static std::random_device rd;
  static const char* kHex = "0123456789abcdef";
  std::string out;
  while (out.size() < 2 * bytes) {
    uint32_t v = rd();
    for (int i = 0; i < 4 && out.size() < 2 * bytes; ++i, v >>= 8) {
      out += kHex[(v >> 4) & 0xf];
      out += kHex[v & 0xf];
    }
  }
  return out;
}

std::string Printable(const std::string& s, size_t max) {
  std::string out;
  for (unsigned char c : s.substr(0, max)) out += (c >= 0x20 && c < 0x7f) ? char(c) : '?';
  if (s.size() > max) out += "...";
  return out;
}

Members::Members(std::string incarnation, std::chrono::milliseconds heartbeat_interval,
                 uint32_t liveness)
    : incarnation_(std::move(incarnation)),
      heartbeat_interval_(heartbeat_interval),
      liveness_(liveness) {}

Member* Members::Find(const std::string& id) {
  auto it = members_.find(id);
  return it == members_.end() ? nullptr : &it->second;
}

const Member* Members::Find(const std::string& id) const {
  auto it = members_.find(id);
  return it == members_.end() ? nullptr : &it->second;
}

StatusOr<Member*> Members::Register(const mtc::v1::Register& r, Clock::time_point now) {
  if (r.member_id().empty() || r.role() == mtc::v1::MEMBER_ROLE_UNSPECIFIED) {
    return InvalidArgument("Register needs member_id and role");
  }
  if (r.member_id().size() > 256) {
    return InvalidArgument("Register: member_id is longer than 256 bytes");
  }
  for (unsigned char c : r.member_id()) {
    if (c < 0x20 || c >= 0x7f) return InvalidArgument("Register: member_id must be printable ASCII");
  }
  if (const Member* live = Find(r.member_id())) {
    const auto ago = std::chrono::duration_cast<std::chrono::milliseconds>(now - live->last_seen);
    const auto dl = std::chrono::duration_cast<std::chrono::milliseconds>(deadline());
    return InvalidArgument("Register: member id '" + r.member_id() +
                           "' is held by a live member (last heard " +
                           std::to_string(ago.count()) +
                           " ms ago); it can be registered again once that member misses its "
                           "heartbeats for " +
                           std::to_string(dl.count()) + " ms");
  }
  Member& m = members_[r.member_id()];
  m = Member{};
  m.id = r.member_id();
  m.role = r.role();
  m.last_seen = now;
  m.session = RandomHex(16);
  return &m;
}

Member* Members::Authenticate(const std::string& kind, const std::string& member_id,
                              const std::string& session, Refusal* why) {
  Member* m = Find(member_id);
  if (!m) {
    ++stale_reports_;
    *why = {NotFound("refused " + kind + " from unknown member '" + Printable(member_id) +
                     "' (not registered with this server incarnation " + incarnation_ + ")"),
            mtc::v1::ERROR_CODE_UNSPECIFIED};
    return nullptr;
  }
  if (session.empty() || session != m->session) {
    *why = {InvalidArgument("refused " + kind + ": it names member '" + Printable(member_id) +
                            "' but " +
                            (session.empty() ? "carries no session token"
                                             : "carries a wrong session token") +
                            " (Envelope.session must be the one its RegisterReply gave)"),
            mtc::v1::ERROR_CODE_UNAUTHENTICATED};
    return nullptr;
  }
  return m;
}

ReportCheck Members::CheckReport(const Member& m, const std::string& kind,
                                 const std::string& job_id, const std::string& assignment_id) {
  if (assignment_id.empty()) {
    return {ReportCheck::kRefused,
            kind + " from " + Printable(m.id) +
                " names no assignment_id: reports are accepted only for the sender's current "
                "assignment"};
  }
  if (m.assignment && m.assignment->assignment_id() == assignment_id) {
    if (m.assignment->job_id() == job_id) return {ReportCheck::kCurrent, ""};
    return {ReportCheck::kRefused, kind + " from " + Printable(m.id) + ": job_id '" +
                                       Printable(job_id) + "' is not the job of assignment " +
                                       assignment_id + " (" + m.assignment->job_id() + ")"};
  }
  ++stale_reports_;
  return {ReportCheck::kStale,
          "refused stale " + kind + " from " + Printable(m.id) + " (assignment " +
              Printable(assignment_id) + ", current " +
              (m.assignment ? m.assignment->assignment_id() : "none") + "; " +
              std::to_string(stale_reports_) + " stale reports so far)"};
}

std::vector<Member> Members::Expire(Clock::time_point now) {
  std::vector<Member> dead;
  for (auto it = members_.begin(); it != members_.end();) {
    if (now - it->second.last_seen > deadline()) {
      dead.push_back(std::move(it->second));
      it = members_.erase(it);
    } else {
      ++it;
    }
  }
  return dead;
}

std::string Members::NewAssignmentId() {
  std::string id = "a";
  id += std::to_string(++assignment_seq_);
  id += '-';
  id += incarnation_;
  id += '-';
  id += RandomHex(8);
  return id;
}

uint64_t Members::CountRefusal(const std::string& member_id) {
  ++refused_total_;
  if (refused_by_member_.size() < 4096 || refused_by_member_.count(member_id)) {
    ++refused_by_member_[member_id];
  }
  return refused_total_;
}

uint64_t Members::refused(const std::string& member_id) const {
  auto it = refused_by_member_.find(member_id);
  return it == refused_by_member_.end() ? 0 : it->second;
}

}  // namespace mtc::server
