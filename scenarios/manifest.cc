#include "scenarios/manifest.h"

#include <cstdlib>
#include <map>
#include <set>
#include <sstream>

#include "common/file_util.h"

namespace mtc::scenarios {
namespace {

std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> out;
  std::string field;
  std::istringstream is(line);
  while (std::getline(is, field, ',')) out.push_back(field);
  if (!line.empty() && line.back() == ',') out.push_back("");
  return out;
}

bool ParseDouble(const std::string& s, double& out) {
  if (s.empty()) return false;
  char* end = nullptr;
  out = std::strtod(s.c_str(), &end);
  return *end == '\0';
}

bool IsHex64(const std::string& s) {
  if (s.size() != 64) return false;
  for (char c : s)
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  return true;
}

}  // namespace

const std::vector<std::string>& ManifestColumns() {
  static const std::vector<std::string> kColumns = {
      "file",   "split",  "source_category", "country", "minlat",       "minlon",
      "maxlat", "maxlon", "bytes",           "sha256",  "upstream_path"};
  return kColumns;
}

std::string SplitName(mtc::v1::Split split) {
  switch (split) {
    case mtc::v1::SPLIT_TRAIN:
      return "train";
    case mtc::v1::SPLIT_TEST:
      return "test";
    default:
      return "";
  }
}

mtc::v1::Split ParseSplit(const std::string& name) {
  if (name == "train") return mtc::v1::SPLIT_TRAIN;
  if (name == "test") return mtc::v1::SPLIT_TEST;
  return mtc::v1::SPLIT_UNSPECIFIED;
}

StatusOr<std::vector<ManifestRow>> ParseManifest(const std::string& text, const std::string& path) {
  std::istringstream is(text);
  std::string line;
  int line_no = 0;
  std::map<std::string, size_t> column;  // name -> index
  size_t width = 0;
  std::vector<ManifestRow> rows;
  std::set<std::string> files;
  while (std::getline(is, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    std::vector<std::string> f = SplitCsv(line);
    std::string where = path + ":" + std::to_string(line_no);
    if (column.empty()) {
      std::set<std::string> known(ManifestColumns().begin(), ManifestColumns().end());
      for (size_t i = 0; i < f.size(); ++i) {
        if (!known.count(f[i]))
          return InvalidArgument(where + ": unknown manifest column '" + f[i] + "'");
        if (column.count(f[i])) return InvalidArgument(where + ": duplicate column '" + f[i] + "'");
        column[f[i]] = i;
      }
      for (const auto& name : ManifestColumns())
        if (!column.count(name))
          return InvalidArgument(where + ": missing manifest column '" + name + "'");
      width = f.size();
      continue;
    }
    if (f.size() != width) {
      return InvalidArgument(where + ": " + std::to_string(f.size()) + " fields, header has " +
                             std::to_string(width));
    }
    auto get = [&](const char* name) -> const std::string& { return f[column.at(name)]; };
    ManifestRow row;
    row.line = line_no;
    row.file = get("file");
    if (row.file.empty() || row.file.find('/') != std::string::npos) {
      return InvalidArgument(where + ": column 'file': bad file name '" + row.file + "'");
    }
    if (!files.insert(row.file).second)
      return InvalidArgument(where + ": duplicate file '" + row.file + "'");
    row.split = ParseSplit(get("split"));
    if (row.split == mtc::v1::SPLIT_UNSPECIFIED) {
      return InvalidArgument(where + ": column 'split': expected train or test, got '" +
                             get("split") + "'");
    }
    row.source_category = get("source_category");
    if (row.source_category != "intersection" && row.source_category != "roundabout" &&
        row.source_category != "ambiguous") {
      return InvalidArgument(where + ": column 'source_category': unknown category '" +
                             row.source_category + "'");
    }
    row.country = get("country");
    double v[4];
    const char* names[4] = {"minlat", "minlon", "maxlat", "maxlon"};
    for (int i = 0; i < 4; ++i) {
      if (!ParseDouble(get(names[i]), v[i])) {
        return InvalidArgument(where + ": column '" + names[i] + "': not a number: '" +
                               get(names[i]) + "'");
      }
    }
    row.bounds.set_min_lat(v[0]);
    row.bounds.set_min_lon(v[1]);
    row.bounds.set_max_lat(v[2]);
    row.bounds.set_max_lon(v[3]);
    double bytes;
    if (!ParseDouble(get("bytes"), bytes) || bytes < 0) {
      return InvalidArgument(where + ": column 'bytes': not a size: '" + get("bytes") + "'");
    }
    row.bytes = static_cast<uint64_t>(bytes);
    row.sha256 = get("sha256");
    if (!IsHex64(row.sha256)) {
      return InvalidArgument(where + ": column 'sha256': not 64 lower-case hex digits");
    }
    row.upstream_path = get("upstream_path");
    rows.push_back(std::move(row));
  }
  if (column.empty()) return InvalidArgument(path + ": empty manifest (no header)");
  return rows;
}

StatusOr<std::vector<ManifestRow>> ReadManifest(const std::string& path) {
  auto text = ReadFile(path);
  if (!text.ok()) return text.status();
  return ParseManifest(*text, path);
}

}  // namespace mtc::scenarios
