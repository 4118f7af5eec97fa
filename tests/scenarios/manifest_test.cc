#include "scenarios/manifest.h"

#include <gtest/gtest.h>

#include "tests/scenarios/test_util.h"

namespace mtc::scenarios {
namespace {

constexpr const char* kHeader =
    "file,split,source_category,country,minlat,minlon,maxlat,maxlon,bytes,sha256,upstream_path\n";
constexpr const char* kRow =
    "a.osm,test,roundabout,FR,48.1,2.1,48.2,2.2,100,"
    "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855,x/a.osm\n";

TEST(Manifest, ParsesTheBenchmarkManifest) {
  if (!testing::HaveBenchmark()) GTEST_SKIP() << "no benchmark";
  auto rows = ReadManifest(testing::BenchmarkDir() + "/MANIFEST.csv");
  ASSERT_TRUE(rows.ok()) << rows.status().ToString();
  EXPECT_EQ(rows->size(), 115u);
  size_t test = 0;
  for (const auto& r : *rows) test += r.split == mtc::v1::SPLIT_TEST;
  EXPECT_EQ(test, 18u);
}

TEST(Manifest, ParsesARow) {
  auto rows = ParseManifest(std::string(kHeader) + kRow, "m.csv");
  ASSERT_TRUE(rows.ok()) << rows.status().ToString();
  ASSERT_EQ(rows->size(), 1u);
  const ManifestRow& r = (*rows)[0];
  EXPECT_EQ(r.file, "a.osm");
  EXPECT_EQ(r.split, mtc::v1::SPLIT_TEST);
  EXPECT_EQ(r.source_category, "roundabout");
  EXPECT_EQ(r.country, "FR");
  EXPECT_DOUBLE_EQ(r.bounds.max_lon(), 2.2);
  EXPECT_EQ(r.bytes, 100u);
  EXPECT_EQ(r.upstream_path, "x/a.osm");
  EXPECT_EQ(r.line, 2);
}

void ExpectError(const std::string& text, const std::string& needle) {
  auto rows = ParseManifest(text, "bad.csv");
  ASSERT_FALSE(rows.ok()) << "accepted: " << text;
  EXPECT_NE(rows.status().message().find("bad.csv"), std::string::npos) << rows.status().message();
  EXPECT_NE(rows.status().message().find(needle), std::string::npos) << rows.status().message();
}

TEST(Manifest, RejectsBadInput) {
  std::string header = kHeader;
  ExpectError(header.substr(0, header.size() - 1) + ",surprise\n" +
                  std::string(kRow).substr(0, std::string(kRow).size() - 1) + ",1\n",
              "unknown manifest column 'surprise'");
  ExpectError("file,split\na.osm,test\n", "missing manifest column 'source_category'");
  ExpectError(header + "a.osm,test\n", "2 fields");
  std::string row = kRow;
  ExpectError(header + "a.osm,val" + row.substr(10), "column 'split'");
  ExpectError(header + row + row, "duplicate file 'a.osm'");
  ExpectError(header + "a.osm,test,triangle" + row.substr(21), "unknown category 'triangle'");
  ExpectError("", "empty manifest");
  auto missing = ReadManifest("/nonexistent/MANIFEST.csv");
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace mtc::scenarios
