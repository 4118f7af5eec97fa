#include "server/content.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

#include "common/proto_json.h"
#include "common/sha256.h"
#include "scenarios/catalog.h"

namespace mtc::server {
namespace fs = std::filesystem;

namespace {

// An open regular file, not a symlink, and who it is.
struct Opened {
  int fd = -1;
  struct stat st {};
  ~Opened() {
    if (fd >= 0) ::close(fd);
  }
};

Status OpenRegular(const std::string& path, const std::string& name, Opened* out) {
  out->fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW);
  if (out->fd < 0) {
    if (errno == ELOOP) return FailedPrecondition(path + " is a symlink (content " + name + ")");
    return NotFound(path + ": " + std::strerror(errno) + " (content " + name + ")");
  }
  if (::fstat(out->fd, &out->st) != 0 || !S_ISREG(out->st.st_mode)) {
    return FailedPrecondition(path + " is not a regular file (content " + name + ")");
  }
  return Status::Ok();
}

int64_t MtimeNs(const struct stat& st) {
  return int64_t(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec;
}

}  // namespace

StatusOr<mtc::v1::ContentFile> ContentIndex::Describe(const std::string& path,
                                                      const std::string& name,
                                                      const std::string& known_sha256) {
  Opened f;
  MTC_RETURN_IF_ERROR(OpenRegular(path, name, &f));
  const Identity id{f.st.st_dev, f.st.st_ino, uint64_t(f.st.st_size), MtimeNs(f.st)};
  Memo& m = memo_[path];
  if (m.sha256.empty() || !(m.id == id) || (!known_sha256.empty() && m.sha256 != known_sha256)) {
    if (!known_sha256.empty()) {
      m = Memo{id, known_sha256};
    } else {
      auto sha = Sha256Fd(f.fd, path);
      if (!sha.ok()) return sha.status();
      m = Memo{id, *sha};
    }
  }
  mtc::v1::ContentFile out;
  out.set_name(name);
  out.set_sha256(m.sha256);
  out.set_size(m.id.size);
  out.set_server_path(path);
  return out;
}

void ContentIndex::Remember(const std::string& path, const std::string& sha256) {
  Opened f;
  if (!OpenRegular(path, fs::path(path).filename().string(), &f).ok()) return;
  memo_[path] = Memo{Identity{f.st.st_dev, f.st.st_ino, uint64_t(f.st.st_size), MtimeNs(f.st)},
                     sha256};
}

StatusOr<mtc::v1::ContentRef> ContentIndex::Scenario(const std::string& id,
                                                     const std::string& dir) {
  mtc::v1::ContentRef ref;
  ref.set_kind("scenario");
  ref.set_id(id);
  std::string net, routes, net_sha, route_sha;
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
    // The catalog recorded the hashes when it built the files; a member
    // checks what it gets against them (a file changed since fails there,
    // naming both hashes).
    net_sha = s.net_sha256();
    route_sha = s.route_sha256();
    *ref.mutable_scenario() = s;
  } else {
    auto plain = scenarios::FindPlainScenarioFiles(dir);
    if (!plain.ok()) return plain.status();
    net = plain->net;
    routes = plain->routes;
    ref.mutable_scenario()->set_id(id);
  }
  auto n = Describe(net, "net.net.xml", net_sha);
  if (!n.ok()) return n.status();
  auto r = Describe(routes, "routes.rou.xml", route_sha);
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

StatusOr<mtc::v1::ContentChunk> ContentIndex::ReadChunk(const mtc::v1::ContentFile& f,
                                                        uint64_t offset,
                                                        uint32_t max_bytes) const {
  const std::string& path = f.server_path();
  auto changed = [&] {
    return FailedPrecondition(f.name() + " changed on the server since it was assigned");
  };
  auto memo = memo_.find(path);
  if (memo == memo_.end() || memo->second.sha256 != f.sha256()) return changed();
  Opened in;
  if (auto st = OpenRegular(path, f.name(), &in); !st.ok()) return changed();
  const Identity now{in.st.st_dev, in.st.st_ino, uint64_t(in.st.st_size), MtimeNs(in.st)};
  if (!(now == memo->second.id) || now.size != f.size()) return changed();
  if (offset > f.size()) {
    return InvalidArgument("offset " + std::to_string(offset) + " is past the end of " + f.name() +
                           " (" + std::to_string(f.size()) + " bytes)");
  }
  const uint64_t n = std::min<uint64_t>({max_bytes == 0 ? kMaxChunkBytes : max_bytes,
                                         kMaxChunkBytes, f.size() - offset});
  std::string data(n, '\0');
  for (uint64_t got = 0; got < n;) {
    ssize_t r = ::pread(in.fd, data.data() + got, n - got, static_cast<off_t>(offset + got));
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) return DataLoss(path + ": read error at " + std::to_string(offset + got));
    got += static_cast<uint64_t>(r);
  }
  mtc::v1::ContentChunk c;
  c.set_offset(offset);
  c.set_data(std::move(data));
  c.set_total_size(f.size());
  c.set_sha256(f.sha256());
  return c;
}

}  // namespace mtc::server
