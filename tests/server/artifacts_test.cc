// Artifact paths and policy references (server/artifacts.h) on a real
// directory tree and job store.
#include "server/artifacts.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "common/file_util.h"
#include "common/sha256.h"

namespace {

namespace fs = std::filesystem;

class ArtifactsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() / ("mtc-artifacts-" + std::to_string(getpid()) + "-" +
                                         ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(root_);
    fs::create_directories(root_ / "home" / "policies");
    auto store = mtc::server::JobStore::Open((root_ / "home" / "jobs.sqlite").string());
    ASSERT_TRUE(store.ok()) << store.status().ToString();
    store_ = std::move(store).value();
    mtc::v1::SubmitJob submit;
    submit.mutable_train()->set_max_updates(1);
    auto job = store_->CreateJob(submit, 1);
    ASSERT_TRUE(job.ok()) << job.status().ToString();
    ASSERT_EQ(job->job_id(), "job-1");
    artifacts_ = std::make_unique<mtc::server::Artifacts>((root_ / "home").string(),
                                                          std::vector<std::string>{});
    artifacts_->set_store(store_.get());
  }
  void TearDown() override { fs::remove_all(root_); }
  void Write(const fs::path& p, const std::string& data) {
    ASSERT_TRUE(mtc::WriteFileAtomic(p.string(), data).ok());
  }
  fs::path root_;
  std::unique_ptr<mtc::server::JobStore> store_;
  std::unique_ptr<mtc::server::Artifacts> artifacts_;
};

TEST_F(ArtifactsTest, LearnerReportsOnlyTheServersOwnNames) {
  const fs::path dir = fs::path(artifacts_->Dir("job-1"));
  Write(dir / "checkpoints" / "ckpt-000000000100.pb", "x");
  Write(dir / "snapshots" / "policy-0000000100.pb", "x");
  Write(dir / "policy.pb", "x");
  EXPECT_TRUE(artifacts_->LearnerReported("job-1", "checkpoint_path",
                                          (dir / "checkpoints" / "ckpt-000000000100.pb").string())
                  .ok());
  EXPECT_TRUE(artifacts_->LearnerReported("job-1", "policy_path", (dir / "policy.pb").string()).ok());
  for (const std::string& bad :
       {std::string("/etc/passwd"), (dir / ".." / ".." / "jobs.sqlite").string(),
        (dir / "checkpoints" / "ckpt-1x.pb").string(),
        (dir / "snapshots" / ".." / "policy.pb").string()}) {
    auto r = artifacts_->LearnerReported("job-1", "checkpoint_path", bad);
    EXPECT_FALSE(r.ok()) << bad;
    EXPECT_NE(r.status().message().find("LearnerProgress.checkpoint_path"), std::string::npos);
  }
  // A symlink where the file should be is not a regular file in the job's dir.
  fs::remove(dir / "policy.pb");
  fs::create_symlink("/etc/passwd", dir / "policy.pb");
  EXPECT_FALSE(artifacts_->LearnerReported("job-1", "policy_path", (dir / "policy.pb").string()).ok());
  EXPECT_FALSE(artifacts_->FinalPolicy("job-1").has_value());
}

TEST_F(ArtifactsTest, NewestCheckpointOnDiskReplacesARotatedOne) {
  const fs::path dir = fs::path(artifacts_->Dir("job-1")) / "checkpoints";
  ASSERT_TRUE(store_->PutArtifact("job-1", "checkpoint", (dir / "ckpt-000000000100.pb").string()).ok());
  EXPECT_FALSE(artifacts_->Path("job-1", "checkpoint").has_value());
  Write(dir / "ckpt-000000000200.pb", "b");
  Write(dir / "ckpt-000000000300.pb", "c");
  Write(dir / "ckpt-000000000900.pb.tmp.1", "partial");
  EXPECT_EQ(artifacts_->Path("job-1", "checkpoint").value_or(""),
            (dir / "ckpt-000000000300.pb").string());
  EXPECT_FALSE(artifacts_->Path("job-1", "report").has_value());
}

TEST_F(ArtifactsTest, PoliciesResolveFromJobsAndAllowedDirectoriesOnly) {
  mtc::v1::PolicyWeights w;
  w.set_rules("mtc");
  w.set_observation("conflict");
  w.set_obs_dim(88);
  Write(root_ / "home" / "policies" / "p.pb", w.SerializeAsString());
  auto p = artifacts_->ResolvePolicy((root_ / "home" / "policies" / "p.pb").string());
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  EXPECT_EQ(p->record.observation(), "conflict");
  EXPECT_EQ(p->record.obs_dim(), 88u);
  EXPECT_TRUE(artifacts_->ResolvePolicy("tl")->path.empty());
  EXPECT_FALSE(artifacts_->ResolvePolicy("/etc/passwd").ok());
  EXPECT_FALSE(artifacts_->ResolvePolicy((root_ / "home" / "policies" / ".." / "jobs.sqlite").string()).ok());
  EXPECT_EQ(artifacts_->ResolvePolicy("job:job-1").status().code(), mtc::StatusCode::kNotFound);
  EXPECT_EQ(artifacts_->ResolvePolicy("job:job-9").status().code(), mtc::StatusCode::kNotFound);
  EXPECT_EQ(artifacts_->ResolvePolicy("job:job-1:worst").status().code(),
            mtc::StatusCode::kInvalidArgument);
  Write(artifacts_->Dir("job-1") + "/policy.pb", w.SerializeAsString());
  ASSERT_TRUE(store_->PutArtifact("job-1", "policy", artifacts_->Dir("job-1") + "/policy.pb").ok());
  auto job_policy = artifacts_->ResolvePolicy("job:job-1");
  ASSERT_TRUE(job_policy.ok()) << job_policy.status().ToString();
  EXPECT_EQ(job_policy->record.rules(), "mtc");
}

TEST_F(ArtifactsTest, SeedCheckpointKeepsTheJobsOwnNewerOne) {
  Write(root_ / "src.pb", "source");
  fs::rename(root_ / "src.pb", root_ / "ckpt-000000000500.pb");
  auto seeded = artifacts_->SeedCheckpoint("job-1", (root_ / "ckpt-000000000500.pb").string());
  ASSERT_TRUE(seeded.ok()) << seeded.status().ToString();
  EXPECT_EQ(*mtc::ReadFile(*seeded), "source");
  // After a restart the job goes on from its own checkpoint, not the source.
  Write(artifacts_->Dir("job-1") + "/checkpoints/ckpt-000000000600.pb", "own");
  auto again = artifacts_->SeedCheckpoint("job-1", (root_ / "ckpt-000000000500.pb").string());
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(*mtc::ReadFile(*again), "own");
}

}  // namespace

namespace upload {

mtc::v1::UploadArtifact Chunk(const std::string& name, uint64_t offset, const std::string& data,
                              uint64_t total, const std::string& sha) {
  mtc::v1::UploadArtifact u;
  u.set_job_id("job-1");
  u.set_name(name);
  u.set_offset(offset);
  u.set_data(data);
  u.set_total_size(total);
  u.set_sha256(sha);
  return u;
}

}  // namespace upload

// The job's quota holds on every chunk, against what the job's directory
// holds: a chunk that announces more than its transfer began with is
// refused, and so is one after a server restart (when the server no longer
// knows what the transfer announced) whose announced rest would overshoot.
TEST_F(ArtifactsTest, UploadQuotaIsCheckedOnEveryChunk) {
  using upload::Chunk;
  constexpr uint64_t kMiB = 1 << 20;
  artifacts_->set_job_quota_bytes(3 * kMiB);
  const fs::path dir = artifacts_->Dir("job-1");
  fs::create_directories(dir / "checkpoints");
  Write(dir / "checkpoints" / "ckpt-0000000001.pb", std::string(kMiB, 'a'));  // 1 MiB used
  const std::string file(kMiB + kMiB / 2, 'b');
  const std::string sha = mtc::Sha256Hex(file);
  auto first = artifacts_->Receive(
      "job-1", Chunk("checkpoints/ckpt-0000000002.pb", 0, file.substr(0, kMiB), file.size(), sha));
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  EXPECT_EQ(first->received(), kMiB);
  // The same transfer, now announcing 64 MiB: refused.
  const std::string more(kMiB, 'c');
  auto grown = artifacts_->Receive(
      "job-1", Chunk("checkpoints/ckpt-0000000002.pb", kMiB, more, 64 * kMiB, sha));
  ASSERT_FALSE(grown.ok());
  EXPECT_NE(grown.status().message().find("its transfer began with"), std::string::npos)
      << grown.status().message();
  // A restarted server (a new Artifacts) knows nothing of the transfer; the
  // quota still stops it: 2 MiB held + 63 MiB announced > 3 MiB.
  mtc::server::Artifacts restarted((root_ / "home").string(), {});
  restarted.set_store(store_.get());
  restarted.set_job_quota_bytes(3 * kMiB);
  auto after = restarted.Receive(
      "job-1", Chunk("checkpoints/ckpt-0000000002.pb", kMiB, more, 64 * kMiB, sha));
  ASSERT_FALSE(after.ok());
  EXPECT_EQ(after.status().code(), mtc::StatusCode::kInvalidArgument);
  EXPECT_NE(after.status().message().find("quota of 3145728 bytes (2097152 held"),
            std::string::npos)
      << after.status().message();
  // What fits is kept: the rest of the announced 1.5 MiB.
  auto rest = artifacts_->Receive(
      "job-1", Chunk("checkpoints/ckpt-0000000002.pb", kMiB, file.substr(kMiB), file.size(), sha));
  ASSERT_TRUE(rest.ok()) << rest.status().ToString();
  EXPECT_TRUE(rest->complete());
  EXPECT_EQ(mtc::ReadFile((dir / "checkpoints" / "ckpt-0000000002.pb").string()).value(), file);
}

// A probe answers what the server holds of this very transfer and changes
// nothing; another file's hash, or a restarted server, gets 0.
TEST_F(ArtifactsTest, UploadProbeTellsTheOffsetOfTheSameTransferOnly) {
  using upload::Chunk;
  const std::string file(3000, 'p');
  const std::string sha = mtc::Sha256Hex(file);
  ASSERT_TRUE(
      artifacts_->Receive("job-1", Chunk("policy.pb", 0, file.substr(0, 1000), 3000, sha)).ok());
  auto probe = Chunk("policy.pb", 0, "", 3000, sha);
  probe.set_probe(true);
  auto held = artifacts_->Receive("job-1", probe);
  ASSERT_TRUE(held.ok()) << held.status().ToString();
  EXPECT_EQ(held->received(), 1000u);
  EXPECT_FALSE(held->complete());
  auto other = probe;
  other.set_sha256(std::string(64, '0'));
  EXPECT_EQ(artifacts_->Receive("job-1", other)->received(), 0u);
  mtc::server::Artifacts restarted((root_ / "home").string(), {});
  EXPECT_EQ(restarted.Receive("job-1", probe)->received(), 0u);
  // Nothing changed: the transfer goes on from 1000.
  auto next = artifacts_->Receive("job-1", Chunk("policy.pb", 1000, file.substr(1000), 3000, sha));
  ASSERT_TRUE(next.ok()) << next.status().ToString();
  EXPECT_TRUE(next->complete());
}
