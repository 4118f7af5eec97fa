#include "server/job_store.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

namespace {

namespace fs = std::filesystem;

class JobStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("mtc-store-" + std::to_string(getpid()) + "-" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    path_ = (dir_ / "jobs.sqlite").string();
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
  std::string path_;
};

mtc::v1::SubmitJob TrainJob(const std::string& name) {
  mtc::v1::SubmitJob s;
  s.mutable_train()->set_name(name);
  s.mutable_train()->set_max_updates(10);
  return s;
}

TEST_F(JobStoreTest, JobsPersistAcrossReopen) {
  {
    auto store = mtc::server::JobStore::Open(path_);
    ASSERT_TRUE(store.ok()) << store.status().ToString();
    auto a = (*store)->CreateJob(TrainJob("a"), 1000);
    auto b = (*store)->CreateJob(TrainJob("b"), 2000);
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(a->job_id(), "job-1");
    EXPECT_EQ(b->job_id(), "job-2");
    auto st = *b;
    st.set_state(mtc::v1::JOB_STATE_RUNNING);
    ASSERT_TRUE((*store)->UpdateJob(st).ok());
    mtc::v1::JobEvent e;
    e.set_job_id("job-2");
    e.set_message("one");
    EXPECT_EQ(*(*store)->AppendEvent(e), 1u);
    e.set_message("two");
    EXPECT_EQ(*(*store)->AppendEvent(e), 2u);
  }
  auto store = mtc::server::JobStore::Open(path_);
  ASSERT_TRUE(store.ok());
  auto jobs = (*store)->ListJobs(0);
  ASSERT_EQ(jobs.size(), 2u);
  EXPECT_EQ(jobs[0].job_id(), "job-2");  // newest first
  EXPECT_EQ(jobs[0].state(), mtc::v1::JOB_STATE_RUNNING);
  EXPECT_EQ(jobs[1].name(), "a");
  auto active = (*store)->ActiveJobs();
  ASSERT_EQ(active.size(), 2u);
  EXPECT_EQ(active[0].job_id(), "job-1");  // oldest first
  auto events = (*store)->Events("job-2", 1);
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].message(), "two");
  EXPECT_EQ(events[0].seq(), 2u);
  auto c = (*store)->CreateJob(TrainJob("c"), 3000);
  EXPECT_EQ(c->job_id(), "job-3");
}

TEST_F(JobStoreTest, ResultsAreKeyedAndIdempotent) {
  auto store = mtc::server::JobStore::Open(path_);
  ASSERT_TRUE(store.ok());
  mtc::v1::EpisodeMetrics m;
  m.set_scenario_id("s1");
  m.set_avg_wait_s(1.0);
  ASSERT_TRUE((*store)->PutResult("job-1", "k1", m).ok());
  m.set_avg_wait_s(2.0);
  ASSERT_TRUE((*store)->PutResult("job-1", "k1", m).ok());  // re-sent: replaces
  ASSERT_TRUE((*store)->PutResult("job-1", "k2", m).ok());
  auto results = (*store)->Results("job-1");
  ASSERT_EQ(results.size(), 2u);
  EXPECT_DOUBLE_EQ(results[0].avg_wait_s(), 2.0);
  EXPECT_EQ((*store)->ResultKeys("job-1"), (std::vector<std::string>{"k1", "k2"}));
  EXPECT_TRUE((*store)->Results("job-9").empty());
}

TEST_F(JobStoreTest, MissingJobAndArtifactAreNamed) {
  auto store = mtc::server::JobStore::Open(path_);
  ASSERT_TRUE(store.ok());
  auto j = (*store)->GetJob("job-42");
  EXPECT_EQ(j.status().code(), mtc::StatusCode::kNotFound);
  EXPECT_NE(j.status().message().find("job-42"), std::string::npos);
  mtc::v1::JobStatus ghost;
  ghost.set_job_id("job-42");
  EXPECT_EQ((*store)->UpdateJob(ghost).code(), mtc::StatusCode::kNotFound);
  EXPECT_FALSE((*store)->GetArtifact("job-1", "policy").has_value());
  ASSERT_TRUE((*store)->PutArtifact("job-1", "policy", "/x/policy.pb").ok());
  EXPECT_EQ(*(*store)->GetArtifact("job-1", "policy"), "/x/policy.pb");
}

TEST_F(JobStoreTest, GarbageFileIsRefusedAndLeftAlone) {
  {
    std::ofstream out(path_, std::ios::binary);
    out << "this is not an sqlite database, just text that must survive";
  }
  auto store = mtc::server::JobStore::Open(path_);
  ASSERT_FALSE(store.ok());
  EXPECT_NE(store.status().message().find(path_), std::string::npos) << store.status().ToString();
  std::ifstream in(path_);
  std::string text((std::istreambuf_iterator<char>(in)), {});
  EXPECT_EQ(text.rfind("this is not", 0), 0u);
}

}  // namespace
