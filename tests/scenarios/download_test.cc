// Download against a local HTTP server (python3 -m http.server style, on an
// ephemeral port) serving the benchmark maps under their upstream paths.
// Never touches the network.
#include "scenarios/download.h"

#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>

#include "common/sha256.h"
#include "tests/scenarios/test_util.h"

extern char** environ;

namespace mtc::scenarios {
namespace {

namespace fs = std::filesystem;

// A static file server for `root` on 127.0.0.1:<ephemeral>.
class LocalHttpServer {
 public:
  explicit LocalHttpServer(const std::string& root) {
    int out[2];
    if (pipe(out) != 0) return;
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, out[1], 1);
    posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_addclose(&actions, out[0]);
    // /moved/<path> answers 302 with Location /<path> (a redirect to follow).
    const char* script =
        "import functools, http.server, sys\n"
        "class H(http.server.SimpleHTTPRequestHandler):\n"
        "    def do_GET(self):\n"
        "        if self.path.startswith('/moved/'):\n"
        "            self.send_response(302)\n"
        "            self.send_header('Location', self.path[len('/moved'):])\n"
        "            self.end_headers()\n"
        "            return\n"
        "        super().do_GET()\n"
        "h = functools.partial(H, directory=sys.argv[1])\n"
        "s = http.server.ThreadingHTTPServer(('127.0.0.1', 0), h)\n"
        "print(s.server_address[1], flush=True)\n"
        "s.serve_forever()\n";
    std::vector<std::string> args = {"/usr/bin/python3", "-c", script, root};
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    int rc = posix_spawn(&pid_, argv[0], &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    close(out[1]);
    if (rc != 0) {
      pid_ = -1;
      close(out[0]);
      return;
    }
    std::string line;
    char c;
    while (read(out[0], &c, 1) == 1 && c != '\n') line += c;
    close(out[0]);
    port_ = std::atoi(line.c_str());
  }
  ~LocalHttpServer() {
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      waitpid(pid_, nullptr, 0);
    }
  }
  int port() const { return port_; }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
};

TEST(Download, FetchesAndVerifiesAgainstTheManifest) {
  if (!testing::HaveBenchmark()) GTEST_SKIP() << "no benchmark";
  auto rows = ReadManifest(testing::BenchmarkDir() + "/MANIFEST.csv");
  ASSERT_TRUE(rows.ok());
  testing::TempDir www, out;
  std::vector<ManifestRow> wanted;
  for (const auto& r : *rows) {
    if (r.file == "train-intersection-map_47.osm" || r.file == "test-roundabout-map-19-new.osm") {
      fs::path served = fs::path(www.path()) / r.upstream_path;
      fs::create_directories(served.parent_path());
      fs::create_symlink(fs::absolute(testing::BenchmarkDir() + "/osm/" + r.file), served);
      wanted.push_back(r);
    }
  }
  ASSERT_EQ(wanted.size(), 2u);
  // Served with different bytes than the manifest says: must be refused.
  ManifestRow tampered = wanted[0];
  tampered.file = "tampered.osm";
  tampered.upstream_path = "x/tampered.osm";
  testing::WriteText(www / "x/tampered.osm",
                     testing::ReadText(testing::BenchmarkDir() + "/osm/" + wanted[0].file) + " ");
  // Not served at all.
  ManifestRow absent = wanted[0];
  absent.file = "absent.osm";
  absent.upstream_path = "x/absent.osm";

  LocalHttpServer server(www.path());
  ASSERT_GT(server.port(), 0);
  DownloadOptions o;
  o.base_url = "http://127.0.0.1:" + std::to_string(server.port()) + "/";
  o.out_dir = out.path();
  o.retries = 0;
  o.timeout_s = 20;
  std::vector<ManifestRow> all = wanted;
  all.push_back(tampered);
  all.push_back(absent);
  auto s = DownloadMaps(all, o);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->downloaded, 2u);
  ASSERT_EQ(s->failures.size(), 2u);
  EXPECT_NE(s->failures[0].find("tampered.osm"), std::string::npos);
  EXPECT_NE(s->failures[0].find("does not match"), std::string::npos) << s->failures[0];
  EXPECT_NE(s->failures[1].find("absent.osm"), std::string::npos);
  EXPECT_NE(s->failures[1].find("404"), std::string::npos) << s->failures[1];
  for (const auto& r : wanted) EXPECT_EQ(*Sha256File(out / r.file), r.sha256);
  // Nothing but the verified maps is left (no partial or rejected file).
  EXPECT_EQ(testing::ListDir(out.path()),
            "test-roundabout-map-19-new.osm train-intersection-map_47.osm");
  // Again: nothing to fetch.
  auto again = DownloadMaps(wanted, o);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->already_present, 2u);
  EXPECT_EQ(again->downloaded, 0u);
}

// Through a redirect (libcurl follows it); a partial file left by an
// interrupted transfer is completed, then verified. Python's http.server
// ignores Range requests, so this exercises the fallback (the server sends
// the whole body: the partial is dropped and fetched again), not a ranged
// resume; that path needs a Range-capable server and is not tested here.
TEST(Download, FollowsRedirectsAndCompletesAPartialFile) {
  if (!testing::HaveBenchmark()) GTEST_SKIP() << "no benchmark";
  auto rows = ReadManifest(testing::BenchmarkDir() + "/MANIFEST.csv");
  ASSERT_TRUE(rows.ok());
  testing::TempDir www, out;
  ManifestRow row;
  for (const auto& r : *rows) {
    if (r.file == "train-intersection-map_47.osm") row = r;
  }
  ASSERT_FALSE(row.file.empty());
  const std::string source = testing::BenchmarkDir() + "/osm/" + row.file;
  fs::path served = fs::path(www.path()) / row.upstream_path;
  fs::create_directories(served.parent_path());
  fs::create_symlink(fs::absolute(source), served);
  const std::string full = testing::ReadText(source);
  testing::WriteText(out / (row.file + ".part"), full.substr(0, full.size() / 3));
  LocalHttpServer server(www.path());
  ASSERT_GT(server.port(), 0);
  DownloadOptions o;
  o.base_url = "http://127.0.0.1:" + std::to_string(server.port()) + "/moved";
  o.out_dir = out.path();
  o.retries = 0;
  o.timeout_s = 20;
  auto s = DownloadMaps({row}, o);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->downloaded, 1u) << (s->failures.empty() ? "" : s->failures[0]);
  EXPECT_EQ(*Sha256File(out / row.file), row.sha256);
  EXPECT_EQ(testing::ListDir(out.path()), row.file);
}

TEST(Download, DefaultSourceIsTheUpstreamCommit) {
  EXPECT_NE(std::string(kDefaultBaseUrl)
                .find("xiaochy/MixedTraffic-Benchmark/54b0efe4feb6c1ff0e5d6975abaa97022a3765e3"),
            std::string::npos);
}

}  // namespace
}  // namespace mtc::scenarios
