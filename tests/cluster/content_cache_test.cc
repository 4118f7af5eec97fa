// ContentCache against a fake server (an in-memory file store behind the
// ChunkFetcher): what comes is checked against the reference chunk by chunk
// and by hash, a broken transfer publishes nothing and resumes, a hit costs
// no transfer, the least recently used unpinned entries go first.
#include "cluster/content_cache.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <map>
#include <random>
#include <thread>

#include "common/file_util.h"
#include "common/sha256.h"

namespace mtc::cluster {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

std::string Bytes(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::string s(n, '\0');
  for (auto& c : s) c = static_cast<char>(rng());
  return s;
}

// The server's side: files by (kind, id, name), served in chunks; `tamper`
// may change a chunk before it is returned.
struct FakeServer {
  std::map<std::string, std::string> files;  // "kind/id/name" -> bytes
  std::function<void(mtc::v1::ContentChunk*, uint64_t offset)> tamper;
  std::vector<uint64_t> offsets;  // every requested offset, in order
  int fail_after = -1;             // requests before an Unavailable (-1: never)

  mtc::v1::ContentFile Add(const std::string& kind, const std::string& id, const std::string& name,
                           const std::string& bytes) {
    files[kind + "/" + id + "/" + name] = bytes;
    mtc::v1::ContentFile f;
    f.set_name(name);
    f.set_sha256(Sha256Hex(bytes));
    f.set_size(bytes.size());
    return f;
  }
  ChunkFetcher Fetcher() {
    return [this](const mtc::v1::ContentRef& ref, const mtc::v1::ContentFile& file, uint64_t offset,
                  uint32_t max) -> StatusOr<mtc::v1::ContentChunk> {
      offsets.push_back(offset);
      if (fail_after == 0) return Unavailable("server gone");
      if (fail_after > 0) --fail_after;
      const std::string& bytes = files.at(ref.kind() + "/" + ref.id() + "/" + file.name());
      mtc::v1::ContentChunk c;
      c.set_offset(offset);
      c.set_data(bytes.substr(offset, max));
      c.set_total_size(bytes.size());
      c.set_sha256(Sha256Hex(bytes));
      if (tamper) tamper(&c, offset);
      return c;
    };
  }
};

class ContentCacheTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() /
            ("mtc-cache-" + std::to_string(getpid()) + "-" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(root_);
    fs::create_directories(root_);
  }
  void TearDown() override { fs::remove_all(root_); }

  // A scenario bundle of a network of `net_bytes` and a small route file.
  mtc::v1::ContentRef Scenario(const std::string& id, size_t net_bytes, uint32_t seed = 1) {
    mtc::v1::ContentRef ref;
    ref.set_kind("scenario");
    ref.set_id(id);
    *ref.add_files() = server_.Add("scenario", id, "net.net.xml", Bytes(net_bytes, seed));
    *ref.add_files() = server_.Add("scenario", id, "routes.rou.xml", "<routes/>" + id);
    ref.mutable_scenario()->set_id(id);
    ref.mutable_scenario()->set_net_path("../../topologies/x/net.net.xml");
    ref.mutable_scenario()->set_demand_veh_h(3000);
    return ref;
  }
  std::string Part(const mtc::v1::ContentRef& ref, const std::string& name) const {
    return (root_ / "cache" / ".staging" / ContentCache::Key(ref) / (name + ".part")).string();
  }

  fs::path root_;
  FakeServer server_;
};

TEST_F(ContentCacheTest, FetchesInChunksVerifiesAndThenHitsWithoutTransfer) {
  ContentCache cache((root_ / "cache").string(), 0);
  const auto ref = Scenario("s1", 2'500'000);
  auto pin = cache.Ensure(ref, server_.Fetcher());
  ASSERT_TRUE(pin.ok()) << pin.status().ToString();
  EXPECT_EQ(*ReadFile(pin->file("net.net.xml")), server_.files.at("scenario/s1/net.net.xml"));
  EXPECT_EQ(*ReadFile(pin->file("routes.rou.xml")), "<routes/>s1");
  // scenario.json names the bundle's files, not the server's layout.
  auto json = ReadFile(pin->file("scenario.json"));
  ASSERT_TRUE(json.ok());
  EXPECT_NE(json->find("\"net_path\": \"net.net.xml\""), std::string::npos) << *json;
  EXPECT_NE(json->find("\"route_path\": \"routes.rou.xml\""), std::string::npos) << *json;
  EXPECT_NE(json->find("3000"), std::string::npos);
  // 2.5 MB in chunks of at most 1 MiB, one for the routes.
  EXPECT_EQ(server_.offsets, (std::vector<uint64_t>{0, 1u << 20, 2u << 20, 0}));
  auto s = cache.stats();
  EXPECT_EQ(s.misses, 1u);
  EXPECT_EQ(s.hits, 0u);
  EXPECT_EQ(s.bytes_fetched, 2'500'000u + 11u);

  const auto requests = server_.offsets.size();
  auto again = cache.Ensure(ref, server_.Fetcher());
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->dir(), pin->dir());
  EXPECT_EQ(server_.offsets.size(), requests) << "a hit asks the server nothing";
  EXPECT_EQ(cache.stats().hits, 1u);
  EXPECT_EQ(cache.stats().bytes_fetched, s.bytes_fetched);
  // Another cache object on the same directory (another process) hits too.
  ContentCache other((root_ / "cache").string(), 0);
  ASSERT_TRUE(other.Ensure(ref, server_.Fetcher()).ok());
  EXPECT_EQ(other.stats().hits, 1u);
  EXPECT_EQ(server_.offsets.size(), requests);
}

TEST_F(ContentCacheTest, CorruptedTransferIsDataLossPublishesNothingAndIsRetried) {
  ContentCache cache((root_ / "cache").string(), 0);
  const auto ref = Scenario("s1", 1'500'000);
  // A flipped byte in the second chunk: only the whole file's hash shows it.
  server_.tamper = [](mtc::v1::ContentChunk* c, uint64_t offset) {
    if (offset > 0 && !c->data().empty()) (*c->mutable_data())[17] ^= 0x40;
  };
  auto pin = cache.Ensure(ref, server_.Fetcher());
  ASSERT_FALSE(pin.ok());
  EXPECT_EQ(pin.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(pin.status().message().find("sha256 mismatch"), std::string::npos)
      << pin.status().message();
  EXPECT_NE(pin.status().message().find("net.net.xml"), std::string::npos);
  EXPECT_FALSE(fs::exists(root_ / "cache" / "scenario" / ContentCache::Key(ref)));
  EXPECT_FALSE(fs::exists(Part(ref, "net.net.xml"))) << "the corrupted file is dropped";
  server_.tamper = nullptr;
  auto retry = cache.Ensure(ref, server_.Fetcher());
  ASSERT_TRUE(retry.ok()) << retry.status().ToString();
  EXPECT_EQ(*ReadFile(retry->file("net.net.xml")), server_.files.at("scenario/s1/net.net.xml"));
}

TEST_F(ContentCacheTest, TruncatedOversizedOrChangedChunksAreRefused) {
  const auto ref = Scenario("s1", 300'000);
  struct Case {
    const char* name;
    std::function<void(mtc::v1::ContentChunk*, uint64_t)> tamper;
    const char* says;
  } cases[] = {
      {"truncated", [](mtc::v1::ContentChunk* c, uint64_t) { c->clear_data(); }, "truncated"},
      {"oversized",
       [](mtc::v1::ContentChunk* c, uint64_t) { c->mutable_data()->append(std::string(10, 'x')); },
       "asked for at most"},
      {"other hash",
       [](mtc::v1::ContentChunk* c, uint64_t) { c->set_sha256(std::string(64, 'a')); },
       "different file"},
      {"other size", [](mtc::v1::ContentChunk* c, uint64_t) { c->set_total_size(12); },
       "different file"},
      {"other offset", [](mtc::v1::ContentChunk* c, uint64_t) { c->set_offset(5); }, "offset 5"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    ContentCache cache((root_ / c.name).string(), 0);
    server_.tamper = c.tamper;
    auto pin = cache.Ensure(ref, server_.Fetcher());
    ASSERT_FALSE(pin.ok());
    EXPECT_EQ(pin.status().code(), StatusCode::kDataLoss) << pin.status().ToString();
    EXPECT_NE(pin.status().message().find(c.says), std::string::npos) << pin.status().message();
    EXPECT_FALSE(fs::exists(root_ / c.name / "scenario" / ContentCache::Key(ref)));
  }
}

TEST_F(ContentCacheTest, InterruptedTransferResumesWhereItStopped) {
  ContentCache cache((root_ / "cache").string(), 0);
  const auto ref = Scenario("s1", 3'000'000);
  server_.fail_after = 2;  // two chunks, then the server is gone
  auto pin = cache.Ensure(ref, server_.Fetcher());
  ASSERT_FALSE(pin.ok());
  EXPECT_EQ(pin.status().code(), StatusCode::kUnavailable);
  EXPECT_EQ(fs::file_size(Part(ref, "net.net.xml")), 2u << 20) << "kept for the next attempt";
  server_.fail_after = -1;
  server_.offsets.clear();
  auto again = cache.Ensure(ref, server_.Fetcher());
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_EQ(server_.offsets.front(), 2u << 20) << "resumed at the first missing byte";
  EXPECT_EQ(*ReadFile(again->file("net.net.xml")), server_.files.at("scenario/s1/net.net.xml"));
  EXPECT_EQ(cache.stats().bytes_fetched, 3'000'000u + 11u);
}

TEST_F(ContentCacheTest, MalformedReferencesAreRefusedBeforeAnythingIsWritten) {
  ContentCache cache((root_ / "cache").string(), 0);
  auto base = Scenario("s1", 100);
  std::vector<std::pair<std::string, mtc::v1::ContentRef>> bad;
  for (const char* name : {"../../etc/passwd", "a/b", ".pin", "..", "scenario.json", ""}) {
    auto r = base;
    r.mutable_files(0)->set_name(name);
    bad.emplace_back(std::string("file name '") + name + "'", r);
  }
  {
    auto r = base;
    r.mutable_files(1)->set_sha256("abc");
    bad.emplace_back("short hash", r);
  }
  {
    auto r = base;
    r.set_kind("../x");
    bad.emplace_back("kind", r);
  }
  {
    auto r = base;
    r.clear_files();
    bad.emplace_back("no files", r);
  }
  for (const auto& [what, ref] : bad) {
    server_.offsets.clear();
    auto pin = cache.Ensure(ref, server_.Fetcher());
    EXPECT_EQ(pin.status().code(), StatusCode::kInvalidArgument) << what;
    EXPECT_TRUE(server_.offsets.empty()) << what;
  }
  EXPECT_FALSE(fs::exists(root_ / "cache")) << "nothing was created";
}

TEST_F(ContentCacheTest, EvictsLeastRecentlyUsedUnpinnedEntriesDownToTheCap) {
  // Cap 3.5 MB, entries of 1 MB: the fourth evicts the least recently used.
  ContentCache cache((root_ / "cache").string(), 3'500'000);
  std::vector<mtc::v1::ContentRef> refs;
  for (int i = 0; i < 5; ++i) refs.push_back(Scenario("s" + std::to_string(i), 1'000'000, i + 1));
  auto entry = [&](int i) { return root_ / "cache" / "scenario" / ContentCache::Key(refs[i]); };
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(cache.Ensure(refs[i], server_.Fetcher()).ok());
    std::this_thread::sleep_for(20ms);  // distinct use times
  }
  ASSERT_TRUE(cache.Ensure(refs[0], server_.Fetcher()).ok());  // s0 used again: s1 is oldest
  std::this_thread::sleep_for(20ms);
  ASSERT_TRUE(cache.Ensure(refs[3], server_.Fetcher()).ok());
  EXPECT_TRUE(fs::exists(entry(0)));
  EXPECT_FALSE(fs::exists(entry(1))) << "least recently used";
  EXPECT_TRUE(fs::exists(entry(2)));
  EXPECT_TRUE(fs::exists(entry(3)));
  EXPECT_EQ(cache.stats().evictions, 1u);
  EXPECT_LE(cache.SizeBytes(), 3'500'000u);
  // A pinned entry stays even when it is the oldest: s2 is, s0 goes instead.
  std::this_thread::sleep_for(20ms);
  auto held = cache.Ensure(refs[2], server_.Fetcher());
  ASSERT_TRUE(held.ok());
  std::this_thread::sleep_for(20ms);
  ASSERT_TRUE(cache.Ensure(refs[0], server_.Fetcher()).ok());
  std::this_thread::sleep_for(20ms);
  {
    // s2 is the most recent now; make it the oldest by hand, pinned.
    fs::last_write_time(entry(2) / ".pin", fs::file_time_type::clock::now() - 1h);
  }
  ASSERT_TRUE(cache.Ensure(refs[4], server_.Fetcher()).ok());
  EXPECT_TRUE(fs::exists(entry(2))) << "pinned: never evicted";
  EXPECT_FALSE(fs::exists(entry(3))) << "the oldest unpinned";
}

TEST_F(ContentCacheTest, ProcessesSharingTheDirectoryFetchOnce) {
  const auto ref = Scenario("s1", 2'000'000);
  // Two processes race for the same entry; the per-key lock lets one fetch.
  pid_t kids[2];
  for (auto& k : kids) {
    k = fork();
    if (k == 0) {
      ContentCache cache((root_ / "cache").string(), 0);
      auto pin = cache.Ensure(ref, server_.Fetcher());
      const bool ok = pin.ok() && *ReadFile(pin->file("net.net.xml")) ==
                                      server_.files.at("scenario/s1/net.net.xml");
      _exit(ok ? (cache.stats().misses == 1 ? 10 : 11) : 1);
    }
  }
  int fetched = 0, hit = 0;
  for (pid_t k : kids) {
    int status = 0;
    ASSERT_EQ(waitpid(k, &status, 0), k);
    ASSERT_TRUE(WIFEXITED(status));
    fetched += WEXITSTATUS(status) == 10;
    hit += WEXITSTATUS(status) == 11;
  }
  EXPECT_EQ(fetched, 1);
  EXPECT_EQ(hit, 1);
}

TEST_F(ContentCacheTest, ReadableServerPathIsLinkedNotFetchedWhenItsHashMatches) {
  const auto ref0 = Scenario("s1", 50'000);
  auto ref = ref0;
  const fs::path shared = root_ / "server" / "net.net.xml";
  ASSERT_TRUE(WriteFileAtomic(shared.string(), server_.files.at("scenario/s1/net.net.xml")).ok());
  ref.mutable_files(0)->set_server_path(shared.string());
  ContentCache cache((root_ / "cache").string(), 0);
  ASSERT_TRUE(cache.Ensure(ref, server_.Fetcher()).ok());
  EXPECT_EQ(cache.stats().files_linked, 1u);
  EXPECT_EQ(server_.offsets, std::vector<uint64_t>{0}) << "only the routes were fetched";
  // A server_path whose content differs is not used: fetched instead.
  auto other = Scenario("s2", 50'000, 7);
  const fs::path stale = root_ / "server" / "stale.net.xml";
  ASSERT_TRUE(WriteFileAtomic(stale.string(), "not the network").ok());
  other.mutable_files(0)->set_server_path(stale.string());
  server_.offsets.clear();
  auto pin = cache.Ensure(other, server_.Fetcher());
  ASSERT_TRUE(pin.ok());
  EXPECT_EQ(server_.offsets.size(), 2u);
  EXPECT_EQ(*ReadFile(pin->file("net.net.xml")), server_.files.at("scenario/s2/net.net.xml"));
}

TEST_F(ContentCacheTest, DamagedEntryIsFetchedAgain) {
  ContentCache cache((root_ / "cache").string(), 0);
  const auto ref = Scenario("s1", 200'000);
  std::string dir;
  {
    auto pin = cache.Ensure(ref, server_.Fetcher());
    ASSERT_TRUE(pin.ok());
    dir = pin->dir();
  }
  // Cut short on the member's disk (a crash, a full disk elsewhere).
  fs::resize_file(fs::path(dir) / "net.net.xml", 1000);
  server_.offsets.clear();
  auto again = cache.Ensure(ref, server_.Fetcher());
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_FALSE(server_.offsets.empty()) << "not taken as a hit";
  EXPECT_EQ(*ReadFile(again->file("net.net.xml")), server_.files.at("scenario/s1/net.net.xml"));
  EXPECT_EQ(cache.stats().hits, 0u);
}

TEST_F(ContentCacheTest, CacheThatCannotBeWrittenIsUnavailableNamingIt) {
  // A regular file where the cache directory should be (no root privilege
  // needed; the read-only and full-disk cases run in the multi-host test).
  const fs::path blocked = root_ / "blocked";
  ASSERT_TRUE(WriteFileAtomic(blocked.string(), "x").ok());
  ContentCache cache((blocked / "cache").string(), 0);
  auto pin = cache.Ensure(Scenario("s1", 100), server_.Fetcher());
  ASSERT_FALSE(pin.ok());
  EXPECT_EQ(pin.status().code(), StatusCode::kUnavailable);
  EXPECT_NE(pin.status().message().find((blocked / "cache").string()), std::string::npos)
      << pin.status().message();
}

}  // namespace
}  // namespace mtc::cluster
