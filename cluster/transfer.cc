#include "cluster/transfer.h"

#include <algorithm>
#include <chrono>
#include <thread>

#include "common/file_util.h"
#include "common/sha256.h"

namespace mtc::cluster {

ChunkFetcher ServerFetcher(WorkContext& ctx, const std::string& job_id) {
  return [&ctx, job_id](const mtc::v1::ContentRef& ref, const mtc::v1::ContentFile& file,
                        uint64_t offset, uint32_t max_bytes) -> StatusOr<mtc::v1::ContentChunk> {
    mtc::v1::FetchContent req;
    req.set_job_id(job_id);
    req.set_kind(ref.kind());
    req.set_id(ref.id());
    req.set_file(file.name());
    req.set_offset(offset);
    req.set_max_bytes(max_bytes);
    mtc::v1::ContentChunk chunk;
    Status st = ctx.Call(req, &chunk);
    if (!st.ok()) {
      return Status(st.code(), "fetching " + ref.kind() + " " + ref.id() + " file " + file.name() +
                                   " at " + std::to_string(offset) + ": " + st.message());
    }
    return chunk;
  };
}

Status UploadFile(WorkContext& ctx, const std::string& job_id, const std::string& name,
                  const std::string& local_path, UploadStats* stats, const UploadRetry& retry) {
  const auto t0 = std::chrono::steady_clock::now();
  auto data = ReadFile(local_path);
  if (!data.ok()) return data.status();
  const std::string sha = Sha256Hex(*data);
  const std::string what = "uploading " + local_path + " as " + name;
  auto message = [&](uint64_t offset) {
    mtc::v1::UploadArtifact u;
    u.set_job_id(job_id);
    u.set_name(name);
    u.set_offset(offset);
    u.set_total_size(data->size());
    u.set_sha256(sha);
    return u;
  };
  uint64_t offset = 0;
  int failures = 0;
  auto backoff = retry.first_backoff;
  for (;;) {
    const uint64_t n = std::min<uint64_t>(ContentCache::kChunkBytes, data->size() - offset);
    mtc::v1::UploadArtifact u = message(offset);
    u.set_data(data->substr(offset, n));
    mtc::v1::UploadReply reply;
    Status st = ctx.Call(u, &reply);
    if (st.ok()) {
      if (reply.complete()) break;
      if (reply.received() == offset + n && offset + n < data->size()) {
        offset += n;
        continue;
      }
      st = DataLoss("the server holds " + std::to_string(reply.received()) + " of " +
                    std::to_string(data->size()) + " bytes after the chunk at " +
                    std::to_string(offset) + " and did not keep the file");
    }
    if (++failures >= std::max(1, retry.attempts)) {
      return Status(st.code(), what + ": failed " + std::to_string(failures) +
                                   " times; last at offset " + std::to_string(offset) + ": " +
                                   st.message());
    }
    std::this_thread::sleep_for(backoff);
    backoff = std::min(backoff * 2, retry.max_backoff);
    // Go on from what the server holds of this transfer (a lost reply
    // leaves it a chunk ahead; a refused chunk where it was).
    mtc::v1::UploadArtifact probe = message(0);
    probe.set_probe(true);
    mtc::v1::UploadReply held;
    if (ctx.Call(probe, &held).ok() && held.received() < data->size()) {
      offset = held.received();
    } else {
      offset = 0;
    }
  }
  if (stats) {
    ++stats->files;
    stats->bytes += data->size();
    stats->seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  return Status::Ok();
}

}  // namespace mtc::cluster
