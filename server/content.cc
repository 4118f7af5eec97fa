#include "server/content.h"

#include <sys/stat.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <vector>

#include "common/proto_json.h"
#include "common/sha256.h"

namespace mtc::server {
namespace fs = std::filesystem;

StatusOr<mtc::v1::ContentFile> ContentIndex::Describe(const std::string& path,
                                                      const std::string& name) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) {
    return NotFound(path + ": no such file (content " + name + ")");
  }
  const int64_t mtime = int64_t(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec;
  Memo& m = memo_[path];
  if (m.sha256.empty() || m.size != uintmax_t(st.st_size) || m.mtime_ns != mtime) {
    auto sha = Sha256File(path);
    if (!sha.ok()) return sha.status();
    m = Memo{uintmax_t(st.st_size), mtime, *sha};
    ++hashed_;
  }
  mtc::v1::ContentFile f;
  f.set_name(name);
  f.set_sha256(m.sha256);
  f.set_size(m.size);
  f.set_server_path(path);
  return f;
}

StatusOr<mtc::v1::ContentRef> ContentIndex::Scenario(const std::string& id,
                                                     const std::string& dir) {
  mtc::v1::ContentRef ref;
  ref.set_kind("scenario");
  ref.set_id(id);
  std::string net, routes;
  const fs::path json = fs::path(dir) / "scenario.json";
  std::error_code ec;
  if (fs::exists(json, ec)) {
    mtc::v1::Scenario s;
    MTC_RETURN_IF_ERROR(ReadJsonFile(json.string(), &s, /*ignore_unknown=*/true));
    if (s.net_path().empty() || s.route_path().empty()) {
      return DataLoss(json.string() + ": net_path or route_path is empty");
    }
    net = (fs::path(dir) / s.net_path()).lexically_normal().string();
    routes = (fs::path(dir) / s.route_path()).lexically_normal().string();
    *ref.mutable_scenario() = s;
  } else {
    for (const auto& e : fs::directory_iterator(dir, ec)) {
      const std::string n = e.path().filename().string();
      auto ends = [&](const std::string& suffix) {
        return n.size() > suffix.size() && n.compare(n.size() - suffix.size(), suffix.size(), suffix) == 0;
      };
      if (ends(".net.xml")) net = e.path().string();
      if (ends(".rou.xml")) routes = e.path().string();
    }
    if (net.empty() || routes.empty()) {
      return NotFound("scenario dir " + dir + " has no scenario.json and no *.net.xml / *.rou.xml");
    }
    ref.mutable_scenario()->set_id(id);
  }
  auto n = Describe(net, "net.net.xml");
  if (!n.ok()) return n.status();
  auto r = Describe(routes, "routes.rou.xml");
  if (!r.ok()) return r.status();
  *ref.add_files() = *n;
  *ref.add_files() = *r;
  return ref;
}

StatusOr<mtc::v1::ContentRef> ContentIndex::File(const std::string& kind, const std::string& id,
                                                 const std::string& path) {
  mtc::v1::ContentRef ref;
  ref.set_kind(kind);
  ref.set_id(id);
  auto f = Describe(path, fs::path(path).filename().string());
  if (!f.ok()) return f.status();
  *ref.add_files() = *f;
  return ref;
}

const mtc::v1::ContentFile* FindContent(const mtc::v1::Assignment& a, const std::string& kind,
                                        const std::string& id, const std::string& file) {
  auto in = [&](const mtc::v1::ContentRef& ref) -> const mtc::v1::ContentFile* {
    if (ref.kind() != kind || ref.id() != id) return nullptr;
    for (const auto& f : ref.files()) {
      if (f.name() == file) return &f;
    }
    return nullptr;
  };
  const mtc::v1::ContentFile* found = nullptr;
  if (a.has_train()) {
    for (const auto& r : a.train().scenarios()) {
      if ((found = in(r))) return found;
    }
  }
  if (a.has_eval()) {
    for (const auto& t : a.eval().tasks()) {
      if ((found = in(t.scenario())) || (found = in(t.policy()))) return found;
    }
  }
  if (a.has_learn() && (found = in(a.learn().checkpoint()))) return found;
  return nullptr;
}

StatusOr<mtc::v1::ContentChunk> ReadChunk(const mtc::v1::ContentFile& f, uint64_t offset,
                                          uint32_t max_bytes) {
  const std::string& path = f.server_path();
  std::FILE* in = std::fopen(path.c_str(), "rb");
  if (!in) return NotFound(path + ": " + std::strerror(errno));
  struct stat st {};
  if (::fstat(fileno(in), &st) != 0 || uint64_t(st.st_size) != f.size()) {
    std::fclose(in);
    return FailedPrecondition(f.name() + " changed on the server since it was assigned (" +
                              std::to_string(st.st_size) + " bytes, assigned " +
                              std::to_string(f.size()) + ")");
  }
  if (offset > f.size()) {
    std::fclose(in);
    return InvalidArgument("offset " + std::to_string(offset) + " is past the end of " + f.name() +
                      " (" + std::to_string(f.size()) + " bytes)");
  }
  const uint64_t n = std::min<uint64_t>({max_bytes == 0 ? kMaxChunkBytes : max_bytes,
                                         kMaxChunkBytes, f.size() - offset});
  std::string data(n, '\0');
  if (n > 0 && (::fseeko(in, static_cast<off_t>(offset), SEEK_SET) != 0 ||
                std::fread(data.data(), 1, n, in) != n)) {
    std::fclose(in);
    return DataLoss(path + ": read error at " + std::to_string(offset));
  }
  std::fclose(in);
  mtc::v1::ContentChunk c;
  c.set_offset(offset);
  c.set_data(std::move(data));
  c.set_total_size(f.size());
  c.set_sha256(f.sha256());
  return c;
}

}  // namespace mtc::server
