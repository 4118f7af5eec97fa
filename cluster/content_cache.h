// A member's cache of assignment content (issue 18): scenario bundles,
// policy files and checkpoints, addressed by the sha256 of their files, in a
// directory of the member's own home. A member that lacks an entry fetches
// it from the server in chunks (ChunkFetcher: FetchContent over the cluster
// API), checks every chunk against the reference and the whole file against
// its hash, and publishes the entry atomically; a hit costs a stat and a
// lock, no transfer and no hashing.
//
// Layout under dir: <kind>/<key>/ (complete entries: the files, scenario.json
// for scenarios, .pin), .staging/<key>/ (a transfer in progress: <file>.part,
// resumed where it stopped), .locks/<key>.lock (one transfer per key across
// processes). Several processes may share one cache directory.
//
// Eviction: least recently used first (an entry's .pin mtime is touched on
// every use), down to max_bytes, before a new entry is fetched. An entry in
// use (a Pin held by any process: flock LOCK_SH on its .pin) is never
// evicted, so the cap is soft while the pinned entries alone exceed it.
//
// Shared volume: a file whose ContentFile.server_path this member can read
// with the right size and hash is hard-linked (else copied) instead of
// fetched. Nothing depends on it.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>

#include "common/status.h"
#include "mtc/v1/cluster.pb.h"

namespace mtc::cluster {

// Fetches up to max_bytes of `file` (a file of `ref`) from `offset`.
using ChunkFetcher = std::function<StatusOr<mtc::v1::ContentChunk>(
    const mtc::v1::ContentRef& ref, const mtc::v1::ContentFile& file, uint64_t offset,
    uint32_t max_bytes)>;

struct CacheStats {
  uint64_t hits = 0;           // Ensure answered from a complete entry
  uint64_t misses = 0;         // entries made (fetched or linked)
  uint64_t bytes_fetched = 0;  // payload received from the server
  uint64_t chunks_fetched = 0;
  uint64_t files_linked = 0;   // taken from a readable server_path instead
  uint64_t evictions = 0;
};

class ContentCache {
 public:
  // An entry in use; its directory stays until the pin is dropped.
  class Pin {
   public:
    Pin() = default;
    Pin(Pin&& other) noexcept;
    Pin& operator=(Pin&& other) noexcept;
    Pin(const Pin&) = delete;
    Pin& operator=(const Pin&) = delete;
    ~Pin();
    const std::string& dir() const { return dir_; }
    // The path of one of the entry's files.
    std::string file(const std::string& name) const { return dir_ + "/" + name; }

   private:
    friend class ContentCache;
    std::string dir_;
    int fd_ = -1;
  };

  // max_bytes: the soft cap of the entries' total size. Nothing is created
  // or checked here: a directory that cannot be written fails Ensure, naming
  // it, and the member reports that for the task at hand.
  ContentCache(std::string dir, uint64_t max_bytes);

  // The entry of `ref`, fetched when missing. Refused (InvalidArgument) when
  // the ref is malformed (a file name with '/', no files, no or a bad hash);
  // DataLoss when what came does not match the ref (a truncated, corrupted
  // or oversized chunk, a hash mismatch: the partial file is dropped);
  // Unavailable naming the directory when the cache cannot be written (full,
  // read-only); the fetcher's status when the server refuses.
  StatusOr<Pin> Ensure(const mtc::v1::ContentRef& ref, const ChunkFetcher& fetch);

  // The key of a ref: sha256 over its kind, id, files (name, hash, size) and
  // the scenario it carries. Equal keys, equal content.
  static std::string Key(const mtc::v1::ContentRef& ref);
  // Total size of the complete entries (their files).
  uint64_t SizeBytes() const;
  CacheStats stats() const;
  const std::string& dir() const { return dir_; }

  static constexpr uint32_t kChunkBytes = 1u << 20;

 private:
  Status FetchFile(const mtc::v1::ContentRef& ref, const mtc::v1::ContentFile& file,
                   const std::string& staging, const ChunkFetcher& fetch);
  StatusOr<Pin> TryPin(const std::string& entry);
  void Evict(uint64_t incoming);

  std::string dir_;
  uint64_t max_bytes_;
  mutable std::mutex mu_;
  CacheStats stats_;
};

// A member's home when none is given: $MTC_MEMBER_HOME, else
// $XDG_CACHE_HOME/mtc, else $HOME/.cache/mtc, else /tmp/mtc-member-<uid>.
std::string DefaultMemberHome();

// Checks what a ContentRef may hold before anything is written: kind a
// lower-case word, files plain names (no '/', not "." or ".."), hashes 64
// hex digits. InvalidArgument names the field.
Status ValidateContentRef(const mtc::v1::ContentRef& ref);

}  // namespace mtc::cluster
