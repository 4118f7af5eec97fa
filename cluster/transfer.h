// The member side of content over the cluster API (issue 18): fetching the
// content of an assignment into the member's ContentCache, and a learner's
// upload of its artifacts to the server. Both run on the thread that runs
// the assignment (they use WorkContext's socket).
#pragma once

#include <chrono>
#include <string>

#include "cluster/content_cache.h"
#include "cluster/member_agent.h"
#include "common/status.h"

namespace mtc::cluster {

// FetchContent requests for `job_id` on ctx's socket.
ChunkFetcher ServerFetcher(WorkContext& ctx, const std::string& job_id);

// What an upload did (for the closing figures).
struct UploadStats {
  uint64_t files = 0;
  uint64_t bytes = 0;
  double seconds = 0;  // wall time spent uploading (the caller waits)
};

// How hard an upload tries: every failed chunk (no reply, a refusal, a
// hash the server did not match) counts one attempt; after each the upload
// waits (backoff doubling up to max_backoff) and asks the server what it
// holds (UploadArtifact.probe) to go on from there.
struct UploadRetry {
  int attempts = 6;  // failed chunks before giving up
  std::chrono::milliseconds first_backoff{200};
  std::chrono::milliseconds max_backoff{3000};
};

// Uploads the file at local_path as artifact `name` of job_id (see
// UploadArtifact), in chunks of ContentCache::kChunkBytes; blocks until the
// server holds it complete and verified. A failed chunk, of a file of one
// chunk or many, is retried with backoff and the transfer resumed from the
// server's offset (from 0 when the server holds none of it); after
// retry.attempts failures the last error is returned naming the file, the
// artifact and the attempts.
Status UploadFile(WorkContext& ctx, const std::string& job_id, const std::string& name,
                  const std::string& local_path, UploadStats* stats = nullptr,
                  const UploadRetry& retry = UploadRetry());

}  // namespace mtc::cluster
