#include <gtest/gtest.h>

#include <unistd.h>

#include <cstdlib>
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
  EXPECT_NE(err.find("unknown option --nope"), std::string::npos);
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

TEST(Flags, UnknownOptionNamesTheClosestSpelling) {
  mtc::Flags a("prog", "prog", "t");
  a.Add("scenario", "", "dir");
  a.AddBool("progress", true, "bar");
  testing::internal::CaptureStderr();
  EXPECT_EQ(ParseArgs(a, {"prog", "--scenarion", "x"}), 2);
  std::string err = testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("unknown option --scenarion (did you mean --scenario?)"), std::string::npos)
      << err;
  mtc::Flags b("prog", "prog", "t");
  b.AddBool("progress", true, "bar");
  testing::internal::CaptureStderr();
  EXPECT_EQ(ParseArgs(b, {"prog", "--no-progres"}), 2);
  err = testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("did you mean --no-progress?"), std::string::npos) << err;
  EXPECT_EQ(mtc::ClosestSpelling("zzzzzz", {"scenario", "progress"}), "");
}

TEST(Flags, RequiredChoicesAndListsAreChecked) {
  mtc::Flags a("prog", "prog", "t");
  a.Add("scenario", "", "dir").Required();
  testing::internal::CaptureStderr();
  EXPECT_EQ(ParseArgs(a, {"prog"}), 2);
  std::string err = testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("--scenario"), std::string::npos) << err;
  EXPECT_NE(err.find("required"), std::string::npos) << err;

  mtc::Flags b("prog", "prog", "t");
  b.Add("rules", "mtc", "rule set").Choices({"mtc", "paper"});
  testing::internal::CaptureStderr();
  EXPECT_EQ(ParseArgs(b, {"prog", "--rules", "papr"}), 2);
  err = testing::internal::GetCapturedStderr();
  EXPECT_NE(err.find("--rules: 'papr' is not one of mtc|paper (did you mean 'paper'?)"),
            std::string::npos)
      << err;

  mtc::Flags c("prog", "prog", "t");
  c.AddList("methods", "notl,tl", "methods").Choices({"notl", "tl", "random"});
  c.AddList("pens", "", "penetrations");
  EXPECT_FALSE(ParseArgs(c, {"prog", "--pens", "0.4,0.5", "--pens", "1", "job"}).has_value());
  EXPECT_EQ(c.GetList("methods"), (std::vector<std::string>{"notl", "tl"}));  // the default
  EXPECT_EQ(c.GetNumbers("pens"), (std::vector<double>{0.4, 0.5, 1.0}));
  ASSERT_EQ(c.positional().size(), 1u);
  EXPECT_EQ(c.positional()[0], "job");
  mtc::Flags d("prog", "prog", "t");
  d.AddList("methods", "", "methods").Choices({"notl", "tl"});
  testing::internal::CaptureStderr();
  EXPECT_EQ(ParseArgs(d, {"prog", "--methods", "notl,tll"}), 2);
  EXPECT_NE(testing::internal::GetCapturedStderr().find("'tll' is not one of notl|tl"),
            std::string::npos);
}

TEST(Flags, EmptyValuesRepeatsAndConfigText) {
  mtc::Flags a("prog", "prog", "t");
  a.Add("split", "train", "split");
  a.Add("name", "x", "name");
  a.Add("rules", "", "rules").Choices({"mtc", "paper"});
  a.AddList("ids", "a,b", "ids");
  EXPECT_FALSE(ParseArgs(a, {"prog", "--split=", "--name", "n1", "--name", "n2", "--rules", "",
                             "--ids=,", "pos"})
                   .has_value());
  EXPECT_EQ(a.Get("split"), "");  // empty, not the next argument
  EXPECT_TRUE(a.IsSet("split"));
  EXPECT_EQ(a.Get("name"), "n2");  // the last one counts
  EXPECT_EQ(a.Get("rules"), "");   // empty: allowed beside choices
  EXPECT_TRUE(a.GetList("ids").empty());
  ASSERT_EQ(a.positional().size(), 1u);
  EXPECT_EQ(a.positional()[0], "pos");

  const auto dir = std::filesystem::temp_directory_path() / ("mtc-flags-t-" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const std::string cfg = (dir / "c.ini").string();
  { std::ofstream(cfg) << "# a comment\nkey = \"Zx#[a b\"\npath = /a dir/with spaces\nfast = true\n"; }
  mtc::Flags b("prog", "prog", "t");
  b.Add("key", "", "k");
  b.Add("path", "", "p");
  b.AddBool("fast", false, "f");
  b.EnableConfig();
  EXPECT_FALSE(ParseArgs(b, {"prog", "--config", cfg}).has_value());
  EXPECT_EQ(b.Get("key"), "Zx#[a b");  // text, not TOML
  EXPECT_EQ(b.Get("path"), "/a dir/with spaces");
  EXPECT_TRUE(b.GetBool("fast"));
  std::filesystem::remove_all(dir);
}

TEST(Flags, HelpMarksRequiredChoicesAndNegations) {
  mtc::Flags a("prog", "prog", "t");
  a.Add("scenario", "", "dir").Required();
  a.Add("rules", "mtc", "rule set").Choices({"mtc", "paper"});
  a.AddBool("progress", true, "bar");
  const std::string help = a.HelpText();
  EXPECT_NE(help.find("--scenario VALUE"), std::string::npos) << help;
  EXPECT_NE(help.find("dir (required)"), std::string::npos) << help;
  EXPECT_NE(help.find("--rules mtc|paper"), std::string::npos) << help;
  EXPECT_NE(help.find("--progress, --no-progress"), std::string::npos) << help;
  EXPECT_NE(help.find("bar (default: on)"), std::string::npos) << help;
}

TEST(Flags, EnvironmentAndConfigFileFillUnsetOptions) {
  const auto dir = std::filesystem::temp_directory_path() / ("mtc-flags-" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const std::string cfg = (dir / "opts.ini").string();
  { std::ofstream(cfg) << "steps = 7\nname = from-file\n"; }
  setenv("MTC_TEST_FLAGS_SEED", "42", 1);
  mtc::Flags a("prog", "prog", "t");
  a.Add("steps", "1", "s");
  a.Add("name", "x", "n");
  a.Add("seed", "0", "seed").Env("MTC_TEST_FLAGS_SEED");
  a.EnableConfig();
  EXPECT_FALSE(ParseArgs(a, {"prog", "--config", cfg, "--name", "given"}).has_value());
  EXPECT_EQ(a.GetInt("steps"), 7);
  EXPECT_EQ(a.Get("name"), "given");  // the command line wins over the file
  EXPECT_EQ(a.GetInt("seed"), 42);
  EXPECT_TRUE(a.IsSet("seed"));
  { std::ofstream(cfg) << "stepz = 7\n"; }
  mtc::Flags b("prog", "prog", "t");
  b.Add("steps", "1", "s");
  b.EnableConfig();
  testing::internal::CaptureStderr();
  EXPECT_EQ(ParseArgs(b, {"prog", "--config", cfg}), 2);
  EXPECT_NE(testing::internal::GetCapturedStderr().find("stepz"), std::string::npos);
  unsetenv("MTC_TEST_FLAGS_SEED");
  std::filesystem::remove_all(dir);
}

}  // namespace
