#include "common/sha256.h"

#include <gtest/gtest.h>

#include <string>

#include "scenarios/manifest.h"
#include "tests/scenarios/test_util.h"

namespace mtc::scenarios {
namespace {

// FIPS 180-4 examples, as `printf %s ... | sha256sum` prints them.
TEST(Sha256, KnownVectors) {
  EXPECT_EQ(Sha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(Sha256Hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  EXPECT_EQ(Sha256Hex(std::string(1000000, 'a')),
            "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

TEST(Sha256, PaddingBoundaries) {
  // 55, 56 and 64 bytes straddle the one/two-block padding cases.
  EXPECT_EQ(Sha256Hex(std::string(55, 'a')),
            "9f4390f8d30c2dd92ec9f095b65e2b9ae9b0a925a5258e241c9f1e910f734318");
  EXPECT_EQ(Sha256Hex(std::string(56, 'a')),
            "b35439a4ac6f0948b6d6f9e3c6af0f5f590ce20f1bde7090ef7970686ec6738a");
  EXPECT_EQ(Sha256Hex(std::string(64, 'a')),
            "ffe054fe7ae0cb6dc65c3af9b61d5209f439851db43d0ba5997337df154668eb");
}

TEST(Sha256, IncrementalEqualsOneShot) {
  std::string data;
  for (int i = 0; i < 5000; ++i) data += static_cast<char>((i * 131 + 7) & 0xff);
  for (size_t chunk : {1u, 3u, 63u, 64u, 65u, 1000u}) {
    Sha256 h;
    for (size_t pos = 0; pos < data.size(); pos += chunk)
      h.Update(std::string_view(data).substr(pos, chunk));
    auto digest = h.Final();
    char hex[65];
    for (int i = 0; i < 32; ++i) std::snprintf(hex + 2 * i, 3, "%02x", digest[i]);
    EXPECT_EQ(std::string(hex, 64), Sha256Hex(data)) << "chunk " << chunk;
  }
}

TEST(Sha256, FileMatchesManifestChecksums) {
  if (!testing::HaveBenchmark()) GTEST_SKIP() << "no benchmark at " << testing::BenchmarkDir();
  auto rows = ReadManifest(testing::BenchmarkDir() + "/MANIFEST.csv");
  ASSERT_TRUE(rows.ok()) << rows.status().ToString();
  for (size_t i = 0; i < rows->size(); i += 37) {
    const auto& row = (*rows)[i];
    auto h = Sha256File(testing::BenchmarkDir() + "/osm/" + row.file);
    ASSERT_TRUE(h.ok()) << h.status().ToString();
    EXPECT_EQ(*h, row.sha256) << row.file;
  }
  auto missing = Sha256File("/nonexistent/file.osm");
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_NE(missing.status().message().find("/nonexistent/file.osm"), std::string::npos);
}

}  // namespace
}  // namespace mtc::scenarios
