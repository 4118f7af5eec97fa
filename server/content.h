// The server half of content over the cluster API (issue 18): assignments
// name scenarios, policies and checkpoints by hash (ContentRef), and a
// member fetches what it lacks in chunks (FetchContent). Every request is
// answered from the server's own copy of the member's current assignment:
// content that is not in it is refused, and no path comes from a member.
#pragma once

#include <cstdint>
#include <map>
#include <string>

#include "common/status.h"
#include "mtc/v1/cluster.pb.h"

namespace mtc::server {

// Largest chunk the server sends or takes (a request frame is at most 16 MiB).
inline constexpr uint32_t kMaxChunkBytes = 1u << 20;

class ContentIndex {
 public:
  // Name, size and sha256 of a file; the hash is remembered per (path, size,
  // mtime), so a file is hashed once until it changes. NotFound names it.
  StatusOr<mtc::v1::ContentFile> Describe(const std::string& path, const std::string& name);
  // The bundle of the scenario in `dir` (scenario.json with its network and
  // routes, or a plain dir's one *.net.xml and *.rou.xml).
  StatusOr<mtc::v1::ContentRef> Scenario(const std::string& id, const std::string& dir);
  // A single file (kind "policy" or "checkpoint") under the server's name `id`.
  StatusOr<mtc::v1::ContentRef> File(const std::string& kind, const std::string& id,
                                     const std::string& path);
  size_t hashed_files() const { return hashed_; }

 private:
  struct Memo {
    uintmax_t size = 0;
    int64_t mtime_ns = 0;
    std::string sha256;
  };
  std::map<std::string, Memo> memo_;
  size_t hashed_ = 0;
};

// The file (kind, id, file) of assignment `a`, or nullptr when `a` has none.
const mtc::v1::ContentFile* FindContent(const mtc::v1::Assignment& a, const std::string& kind,
                                        const std::string& id, const std::string& file);

// Up to max_bytes (capped at kMaxChunkBytes) of `f` from offset, read from
// its server_path. FailedPrecondition when the file's size is no longer the
// one assigned (changed under the server); InvalidArgument past its end.
StatusOr<mtc::v1::ContentChunk> ReadChunk(const mtc::v1::ContentFile& f, uint64_t offset,
                                          uint32_t max_bytes);

}  // namespace mtc::server
