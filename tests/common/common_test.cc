#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "common/crc32.h"
#include "common/file_util.h"
#include "common/flags.h"
#include "common/status.h"

namespace {

TEST(Crc32, KnownVectors) {
  EXPECT_EQ(mtc::Crc32("", 0), 0u);
  EXPECT_EQ(mtc::Crc32("123456789", 9), 0xCBF43926u);
  EXPECT_EQ(mtc::Crc32("The quick brown fox jumps over the lazy dog", 43), 0x414FA339u);
  // Chaining equals one pass.
  uint32_t a = mtc::Crc32("12345", 5);
  EXPECT_EQ(mtc::Crc32("6789", 4, a), 0xCBF43926u);
}

TEST(Status, CarriesCodeAndMessage) {
  mtc::Status s = mtc::NotFound("scenario x");
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(s.ToString(), "NOT_FOUND: scenario x");
  mtc::StatusOr<int> v = 3;
  ASSERT_TRUE(v.ok());
  EXPECT_EQ(*v, 3);
  mtc::StatusOr<int> e = mtc::InvalidArgument("bad");
  EXPECT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), mtc::StatusCode::kInvalidArgument);
}

class FileUtilTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("mtc-file-" + std::to_string(::getpid()) + "-" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_;
};

TEST_F(FileUtilTest, WriteAtomicCreatesParentsAndReplaces) {
  std::string path = (dir_ / "a" / "b.bin").string();
  ASSERT_TRUE(mtc::WriteFileAtomic(path, std::string("one\0two", 7)).ok());
  auto got = mtc::ReadFile(path);
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(*got, std::string("one\0two", 7));
  ASSERT_TRUE(mtc::WriteFileAtomic(path, "three").ok());
  EXPECT_EQ(*mtc::ReadFile(path), "three");
  // No temp files left behind.
  int entries = 0;
  for (auto& e : std::filesystem::directory_iterator(dir_ / "a")) {
    (void)e;
    ++entries;
  }
  EXPECT_EQ(entries, 1);
}

TEST_F(FileUtilTest, FailedWriteKeepsOldFile) {
  std::filesystem::create_directories(dir_);
  std::string path = (dir_ / "keep.txt").string();
  ASSERT_TRUE(mtc::WriteFileAtomic(path, "old").ok());
  // The target's directory is a file: the write must fail and leave `path` alone.
  std::string bad = (dir_ / "keep.txt" / "child").string();
  EXPECT_FALSE(mtc::WriteFileAtomic(bad, "new").ok());
  EXPECT_EQ(*mtc::ReadFile(path), "old");
}

TEST_F(FileUtilTest, ReadMissingIsNotFound) {
  auto got = mtc::ReadFile((dir_ / "missing").string());
  ASSERT_FALSE(got.ok());
  EXPECT_EQ(got.status().code(), mtc::StatusCode::kNotFound);
  EXPECT_NE(got.status().message().find("missing"), std::string::npos);
}

std::optional<int> ParseArgs(mtc::Flags& flags, std::vector<std::string> args) {
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  return flags.Parse(static_cast<int>(argv.size()), argv.data());
}

TEST(Flags, ParsesValuesBoolsAndPositionals) {
  mtc::Flags flags("prog", "prog [options]", "test");
  flags.Add("steps", "10", "steps");
  flags.Add("name", "x", "name");
  flags.AddBool("fast", false, "fast");
  flags.AddBool("slow", true, "slow");
  auto rc = ParseArgs(flags, {"prog", "--steps=25", "--name", "abc", "--fast", "--no-slow", "pos"});
  EXPECT_FALSE(rc.has_value());
  EXPECT_EQ(flags.GetInt("steps"), 25);
  EXPECT_EQ(flags.Get("name"), "abc");
  EXPECT_TRUE(flags.GetBool("fast"));
  EXPECT_FALSE(flags.GetBool("slow"));
  EXPECT_TRUE(flags.IsSet("steps"));
  ASSERT_EQ(flags.positional().size(), 1u);
  EXPECT_EQ(flags.positional()[0], "pos");
}

TEST(Flags, UnknownFlagAndMissingValueExitTwo) {
  mtc::Flags a("prog", "prog", "t");
  testing::internal::CaptureStderr();
  EXPECT_EQ(ParseArgs(a, {"prog", "--nope"}), 2);
  std::string err = testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("unknown flag --nope"), std::string::npos);
  mtc::Flags b("prog", "prog", "t");
  b.Add("steps", "1", "s");
  testing::internal::CaptureStderr();
  EXPECT_EQ(ParseArgs(b, {"prog", "--steps"}), 2);
  EXPECT_NE(testing::internal::GetCapturedStderr().find("needs a value"), std::string::npos);
}

TEST(Flags, HelpAndVersionExitZero) {
  mtc::Flags a("prog", "prog [x]", "summary text");
  a.Add("steps", "1", "number of steps");
  testing::internal::CaptureStdout();
  EXPECT_EQ(ParseArgs(a, {"prog", "--help"}), 0);
  std::string out = testing::internal::GetCapturedStdout();
  EXPECT_NE(out.find("usage: prog [x]"), std::string::npos);
  EXPECT_NE(out.find("--steps"), std::string::npos);
  mtc::Flags b("prog", "prog", "t");
  testing::internal::CaptureStdout();
  EXPECT_EQ(ParseArgs(b, {"prog", "--version"}), 0);
  EXPECT_NE(testing::internal::GetCapturedStdout().find("prog 0."), std::string::npos);
}

}  // namespace
