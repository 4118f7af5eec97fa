// The member registry of the cluster API: who is registered with this server
// incarnation, each member's session token, role, current assignment and
// liveness, and the identity rules every cluster message is checked against
// (README "Security"): a member is who its session token says, and reports
// only for its own current assignment.
//
// Bookkeeping only: no sockets, no store (the Server answers and schedules).
// One thread, the Server's.
#pragma once

#include <chrono>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "common/status.h"
#include "mtc/v1/cluster.pb.h"
#include "mtc/v1/common.pb.h"

namespace mtc::server {

// Random hex of `bytes` bytes from the OS (getrandom(2)): session tokens,
// incarnation and assignment ids.
std::string RandomHex(size_t bytes);
// A peer-given name as it may appear in a log line or an event: printable
// ASCII, at most 128 bytes (then "...").
std::string Printable(const std::string& s, size_t max = 128);

struct Member {
  std::string id;
  std::string session;  // the token RegisterReply gave it
  mtc::v1::MemberRole role = mtc::v1::MEMBER_ROLE_UNSPECIFIED;
  std::chrono::steady_clock::time_point last_seen;
  std::optional<mtc::v1::Assignment> assignment;
  uint64_t env_steps = 0;    // reported by a training worker for its assignment
  uint64_t episodes = 0;     // episodes finished in that assignment
  uint64_t transitions = 0;  // transitions the worker reported produced in it
  std::chrono::steady_clock::time_point assigned_at;     // when assignment_id last changed
  std::chrono::steady_clock::time_point last_heartbeat;  // last Heartbeat handled
};

// Why a cluster message was not taken: the status names the rule, `code` is
// what the reply carries.
struct Refusal {
  Status status;
  mtc::v1::ErrorCode code = mtc::v1::ERROR_CODE_UNSPECIFIED;
};

// A report checked against its sender's current assignment.
struct ReportCheck {
  enum Kind {
    kCurrent,  // names the member's current assignment and its job
    kRefused,  // names no assignment, or the current one with a foreign job
    kStale,    // names an assignment that is not (or no longer) the member's
  };
  Kind kind = kCurrent;
  std::string message;  // why, for kRefused and kStale
};

class Members {
 public:
  using Clock = std::chrono::steady_clock;
  using Map = std::map<std::string, Member>;

  // `incarnation`: this server's random id, in every assignment id. A member
  // is dead after `liveness` missed heartbeat intervals.
  Members(std::string incarnation, std::chrono::milliseconds heartbeat_interval,
          uint32_t liveness);

  const std::string& incarnation() const { return incarnation_; }
  Clock::duration deadline() const { return heartbeat_interval_ * liveness_; }

  Map& all() { return members_; }
  const Map& all() const { return members_; }
  size_t size() const { return members_.size(); }
  Member* Find(const std::string& id);
  const Member* Find(const std::string& id) const;
  void Erase(const std::string& id) { members_.erase(id); }

  // A new member under r.member_id with a fresh session token. Refused
  // (InvalidArgument naming the rule): no id or role, an id longer than 256
  // bytes or not printable ASCII, an id held by a live member (a peer taking
  // over another's work) until that member is declared dead or its process
  // exits.
  StatusOr<Member*> Register(const mtc::v1::Register& r, Clock::time_point now);

  // The member `member_id` when `session` is its token; else nullptr and
  // *why: NotFound for an unknown member (declared dead, of an earlier
  // server incarnation, never registered; counted as a stale report),
  // ERROR_CODE_UNAUTHENTICATED for a missing or wrong token.
  Member* Authenticate(const std::string& kind, const std::string& member_id,
                       const std::string& session, Refusal* why);

  // The rule for every report: it must name the member's current
  // assignment, and that assignment's job. Stale reports are counted.
  ReportCheck CheckReport(const Member& m, const std::string& kind, const std::string& job_id,
                          const std::string& assignment_id);

  // Members whose last message is older than deadline(): removed, returned
  // (their assignments are the caller's to reassign).
  std::vector<Member> Expire(Clock::time_point now);

  // a<seq>-<incarnation>-<random>: unique across server restarts, and not
  // guessable by a peer that was not given it.
  std::string NewAssignmentId();

  // Counts a refused message against `member_id` (bounded: at most 4096
  // member ids are tracked, so a peer inventing ids cannot grow the map);
  // returns the total so far.
  uint64_t CountRefusal(const std::string& member_id);
  uint64_t refused_total() const { return refused_total_; }
  uint64_t refused(const std::string& member_id) const;
  void CountStale() { ++stale_reports_; }
  uint64_t stale_reports() const { return stale_reports_; }

 private:
  std::string incarnation_;
  std::chrono::milliseconds heartbeat_interval_;
  uint32_t liveness_;
  Map members_;
  uint64_t assignment_seq_ = 0;
  uint64_t stale_reports_ = 0;
  uint64_t refused_total_ = 0;
  std::map<std::string, uint64_t> refused_by_member_;
};

}  // namespace mtc::server
