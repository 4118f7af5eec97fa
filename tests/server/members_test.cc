// The member registry's identity rules (server/members.h), without sockets;
// security_test.cc checks the same rules against hostile peers over real ones.
#include "server/members.h"

#include <gtest/gtest.h>

#include <set>

namespace {

using mtc::server::Member;
using mtc::server::Members;
using mtc::server::ReportCheck;
using namespace std::chrono_literals;

mtc::v1::Register Reg(const std::string& id, mtc::v1::MemberRole role = mtc::v1::MEMBER_ROLE_WORKER) {
  mtc::v1::Register r;
  r.set_member_id(id);
  r.set_role(role);
  return r;
}

TEST(Members, RegistrationIssuesDistinctSessionsAndRefusesBadOrLiveIds) {
  Members members("inc0", 100ms, 3);
  const auto now = Members::Clock::now();
  auto a = members.Register(Reg("w1"), now);
  auto b = members.Register(Reg("w2"), now);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ((*a)->session.size(), 32u);
  EXPECT_NE((*a)->session, (*b)->session);
  const std::string session = (*a)->session;
  // A live id is not taken over, and its holder keeps its session.
  auto again = members.Register(Reg("w1"), now + 50ms);
  ASSERT_FALSE(again.ok());
  EXPECT_NE(again.status().message().find("held by a live member"), std::string::npos);
  EXPECT_EQ(members.Find("w1")->session, session);
  EXPECT_FALSE(members.Register(Reg(""), now).ok());
  EXPECT_FALSE(members.Register(Reg("x", mtc::v1::MEMBER_ROLE_UNSPECIFIED), now).ok());
  EXPECT_FALSE(members.Register(Reg(std::string(257, 'a')), now).ok());
  EXPECT_NE(members.Register(Reg("bad\nid"), now).status().message().find("printable"),
            std::string::npos);
  EXPECT_EQ(members.size(), 2u);
}

TEST(Members, AuthenticationNeedsTheMembersOwnToken) {
  Members members("inc0", 100ms, 3);
  auto m = members.Register(Reg("w1"), Members::Clock::now());
  ASSERT_TRUE(m.ok());
  mtc::server::Refusal why;
  EXPECT_EQ(members.Authenticate("Heartbeat", "w1", (*m)->session, &why), *m);
  EXPECT_EQ(members.Authenticate("Heartbeat", "w1", "", &why), nullptr);
  EXPECT_EQ(why.code, mtc::v1::ERROR_CODE_UNAUTHENTICATED);
  EXPECT_NE(why.status.message().find("no session token"), std::string::npos);
  EXPECT_EQ(members.Authenticate("Heartbeat", "w1", std::string(32, '0'), &why), nullptr);
  EXPECT_NE(why.status.message().find("wrong session token"), std::string::npos);
  EXPECT_EQ(members.stale_reports(), 0u);
  EXPECT_EQ(members.Authenticate("EvalResult", "ghost", (*m)->session, &why), nullptr);
  EXPECT_EQ(why.status.code(), mtc::StatusCode::kNotFound);
  EXPECT_NE(why.status.message().find("inc0"), std::string::npos);
  EXPECT_EQ(members.stale_reports(), 1u);
}

TEST(Members, ReportsCountOnlyForTheCurrentAssignmentAndItsJob) {
  Members members("inc0", 100ms, 3);
  Member* m = *members.Register(Reg("w1"), Members::Clock::now());
  EXPECT_EQ(members.CheckReport(*m, "EvalResult", "job-1", "").kind, ReportCheck::kRefused);
  EXPECT_EQ(members.CheckReport(*m, "EvalResult", "job-1", "a1").kind, ReportCheck::kStale);
  mtc::v1::Assignment a;
  a.set_job_id("job-1");
  a.set_assignment_id(members.NewAssignmentId());
  m->assignment = a;
  EXPECT_EQ(members.CheckReport(*m, "EvalResult", "job-1", a.assignment_id()).kind,
            ReportCheck::kCurrent);
  auto foreign = members.CheckReport(*m, "EvalResult", "job-2", a.assignment_id());
  EXPECT_EQ(foreign.kind, ReportCheck::kRefused);
  EXPECT_NE(foreign.message.find("job-2"), std::string::npos);
  auto stale = members.CheckReport(*m, "EvalResult", "job-1", "a0-old-0");
  EXPECT_EQ(stale.kind, ReportCheck::kStale);
  EXPECT_NE(stale.message.find(a.assignment_id()), std::string::npos);
  EXPECT_EQ(members.stale_reports(), 2u);
}

TEST(Members, AssignmentIdsCarryTheIncarnationAndAreUnique) {
  Members members("feedbeef", 100ms, 3);
  std::set<std::string> ids;
  for (int i = 0; i < 1000; ++i) {
    const std::string id = members.NewAssignmentId();
    EXPECT_NE(id.find("-feedbeef-"), std::string::npos) << id;
    ids.insert(id);
  }
  EXPECT_EQ(ids.size(), 1000u);
}

TEST(Members, ExpireRemovesOnlyMembersPastTheDeadline) {
  Members members("inc0", 100ms, 3);  // dead after 300 ms
  const auto t0 = Members::Clock::now();
  ASSERT_TRUE(members.Register(Reg("old"), t0).ok());
  ASSERT_TRUE(members.Register(Reg("new"), t0 + 200ms).ok());
  EXPECT_TRUE(members.Expire(t0 + 250ms).empty());
  auto dead = members.Expire(t0 + 350ms);
  ASSERT_EQ(dead.size(), 1u);
  EXPECT_EQ(dead[0].id, "old");
  EXPECT_EQ(members.Find("old"), nullptr);
  EXPECT_NE(members.Find("new"), nullptr);
  // Its id can be registered again, with a new session.
  EXPECT_TRUE(members.Register(Reg("old"), t0 + 360ms).ok());
}

TEST(Members, RefusalCountsAreBoundedPerMemberId) {
  Members members("inc0", 100ms, 3);
  for (int i = 0; i < 5000; ++i) members.CountRefusal("peer-" + std::to_string(i));
  members.CountRefusal("peer-1");
  EXPECT_EQ(members.refused_total(), 5001u);
  EXPECT_EQ(members.refused("peer-1"), 2u);
  EXPECT_EQ(members.refused("peer-4999"), 0u);  // past the 4096 tracked ids
}

}  // namespace
