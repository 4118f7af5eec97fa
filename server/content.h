// The server half of content over the cluster API (issue 18): assignments
// name scenarios, policies and checkpoints by hash (ContentRef), and a
// member fetches what it lacks in chunks (FetchContent). Every request is
// answered from the server's own copy of the member's current assignment:
// content that is not in it is refused, and no path comes from a member.
//
// A file is described once (opened without following a symlink, hashed
// from that descriptor) and served only while it is that same file: a
// chunk is read from a descriptor opened the same way whose device, inode,
// size and mtime are the described ones, so a file swapped afterwards (a
// symlink or another file put in its place by a learner on the same host)
// is refused, never read. One thread (the server's).
#pragma once

#include <sys/types.h>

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
  // Name, size and sha256 of a regular file (not a symlink). The hash is
  // remembered per path with the file's identity (device, inode, size,
  // mtime): a file is hashed once until it changes. `known_sha256` (e.g.
  // the catalog's record) is taken instead of hashing when given. NotFound
  // or FailedPrecondition name the file.
  StatusOr<mtc::v1::ContentFile> Describe(const std::string& path, const std::string& name,
                                          const std::string& known_sha256 = "");
  // The bundle of the scenario in `dir`: scenario.json with its network and
  // routes (their hashes as the catalog recorded them), or a plain dir's one
  // *.net.xml and one *.rou.xml.
  StatusOr<mtc::v1::ContentRef> Scenario(const std::string& id, const std::string& dir);
  // A single file (kind "policy" or "checkpoint") under the server's name `id`.
  StatusOr<mtc::v1::ContentRef> File(const std::string& kind, const std::string& id,
                                     const std::string& path);
  // Records the hash of a file the server just wrote and verified (an
  // upload), so that it is not hashed again.
  void Remember(const std::string& path, const std::string& sha256);
  // Up to max_bytes (capped at kMaxChunkBytes) of `f` from offset, read from
  // its server_path only while that is still the file described (else
  // FailedPrecondition: changed on the server since it was assigned);
  // InvalidArgument past its end.
  StatusOr<mtc::v1::ContentChunk> ReadChunk(const mtc::v1::ContentFile& f, uint64_t offset,
                                            uint32_t max_bytes) const;

 private:
  struct Identity {
    dev_t dev = 0;
    ino_t ino = 0;
    uint64_t size = 0;
    int64_t mtime_ns = 0;
    bool operator==(const Identity& o) const {
      return dev == o.dev && ino == o.ino && size == o.size && mtime_ns == o.mtime_ns;
    }
  };
  struct Memo {
    Identity id;
    std::string sha256;
  };
  std::map<std::string, Memo> memo_;
};

// The file (kind, id, file) of assignment `a`, or nullptr when `a` has none.
const mtc::v1::ContentFile* FindContent(const mtc::v1::Assignment& a, const std::string& kind,
                                        const std::string& id, const std::string& file);

}  // namespace mtc::server
