#include "scenarios/subprocess.h"

#include <gtest/gtest.h>

#include <chrono>

namespace mtc::scenarios {
namespace {

TEST(Subprocess, CapturesOutputAndExitCode) {
  auto r = RunProcess({"/bin/sh", "-c", "echo out; echo err >&2; exit 3"});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->exit_code, 3);
  EXPECT_EQ(r->out, "out\n");
  EXPECT_EQ(r->err, "err\n");
  EXPECT_FALSE(r->timed_out);
}

TEST(Subprocess, PassesEnvironmentAndDirectory) {
  ProcessOptions opts;
  opts.env = {{"MTC_TEST_VALUE", "42"}};
  opts.cwd = "/usr";
  auto r = RunProcess({"/bin/sh", "-c", "echo $MTC_TEST_VALUE; pwd"}, opts);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->out, "42\n/usr\n");
}

TEST(Subprocess, ToolErrorCarriesStderrTail) {
  auto r = RunTool("frobnicate map.osm",
                   {"/bin/sh", "-c", "echo line1 >&2; echo 'Error: broken' >&2; exit 1"});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("frobnicate map.osm"), std::string::npos);
  EXPECT_NE(r.status().message().find("exited with 1"), std::string::npos);
  EXPECT_NE(r.status().message().find("Error: broken"), std::string::npos);
}

TEST(Subprocess, TimesOutAndKills) {
  ProcessOptions opts;
  opts.timeout_s = 0.3;
  auto start = std::chrono::steady_clock::now();
  auto r = RunTool("sleeper", {"/bin/sh", "-c", "sleep 30"}, opts);
  double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("timed out"), std::string::npos);
  EXPECT_LT(s, 5.0);
}

TEST(Subprocess, MissingProgram) {
  auto r = RunProcess({"/nonexistent/tool"});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("/nonexistent/tool"), std::string::npos);
}

TEST(Subprocess, TailLines) {
  EXPECT_EQ(TailLines("a\n\nb\nc\n", 2), "b | c");
  EXPECT_EQ(TailLines("", 2), "");
}

}  // namespace
}  // namespace mtc::scenarios
