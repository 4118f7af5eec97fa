#include "scenarios/build.h"

#include <signal.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <mutex>
#include <regex>
#include <set>
#include <thread>

#include "common/file_util.h"
#include "common/version.h"
#include "scenarios/catalog.h"
#include "scenarios/demand.h"
#include "scenarios/manifest.h"
#include "scenarios/net_reader.h"
#include "common/sha256.h"
#include "scenarios/topology.h"

namespace mtc::scenarios {
namespace {

namespace fs = std::filesystem;

// Bump when the pipeline changes what it writes: every topology rebuilds.
constexpr const char* kPipelineVersion = "mtc-scenarios pipeline 5";
constexpr const char* kNetFile = "net.net.xml";
constexpr const char* kTopologyFile = "topology.json";
constexpr const char* kScenarioFile = "scenario.json";
constexpr const char* kRouteFile = "routes.rou.xml";
constexpr const char* kBuildLog = "build.log";

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

std::string ScenarioId(const std::string& topology_id, uint32_t demand) {
  return topology_id + "-" + std::to_string(demand);
}

std::string BoundsText(const std::optional<mtc::v1::Bounds>& b) {
  if (!b) return "-";
  char buf[160];
  std::snprintf(buf, sizeof(buf), "%.7f,%.7f,%.7f,%.7f", b->min_lat(), b->min_lon(), b->max_lat(),
                b->max_lon());
  return buf;
}

StatusOr<std::string> SourceSha256(const MapSource& source) {
  if (source.files.size() == 1) return Sha256File(source.files[0]);
  std::string joined;
  for (const auto& f : source.files) {
    auto h = Sha256File(f);
    if (!h.ok()) return h.status();
    joined += *h + "\n";
  }
  return Sha256Hex(joined);
}

struct Context {
  BuildOptions options;
  SumoTools tools;
  std::string sumo_version;
};

std::string BuildKey(const Context& ctx, const TopologyInput& in, const std::string& source_sha) {
  std::string material = std::string(kPipelineVersion) + "\n" + source_sha + "\n" +
                         NetconvertOptionsString() + "\n" + ctx.sumo_version + "\n" +
                         in.source_label + "\n" + in.country + "\n" + BoundsText(in.geo_bounds) +
                         "\n";
  for (uint32_t d : ctx.options.demands) material += std::to_string(d) + ",";
  return Sha256Hex(material);
}

// The complete previous build of `in` in the output directory, if any.
std::optional<mtc::v1::TopologyBuild> PreviousBuild(const Context& ctx, const TopologyInput& in) {
  fs::path topo = fs::path(ctx.options.out_dir) / "topologies" / in.id;
  mtc::v1::TopologyBuild previous;
  if (!ReadJsonFile((topo / kTopologyFile).string(), &previous).ok()) return std::nullopt;
  std::error_code ec;
  if (!fs::is_regular_file(topo / kNetFile, ec)) return std::nullopt;
  for (const auto& s : previous.scenarios()) {
    fs::path dir = fs::path(ctx.options.out_dir) / s.dir();
    if (!fs::is_regular_file(dir / kScenarioFile, ec) || !fs::is_regular_file(dir / kRouteFile, ec))
      return std::nullopt;
  }
  return previous;
}

// A previous build of `in` that is complete and has the same key, if any.
std::optional<mtc::v1::TopologyBuild> Reusable(const Context& ctx, const std::string& key,
                                               const TopologyInput& in) {
  auto previous = PreviousBuild(ctx, in);
  if (!previous || previous->build_key() != key) return std::nullopt;
  return previous;
}

// The sha256 of `in`'s source, whose files must exist and, when the manifest
// gives a sha256, match it.
StatusOr<std::string> CheckedSourceSha256(const TopologyInput& in, const std::string& what) {
  for (const auto& f : in.source.files) {
    std::error_code ec;
    if (!fs::is_regular_file(f, ec)) return NotFound(f + ": no such file");
  }
  auto source_sha = SourceSha256(in.source);
  if (!source_sha.ok()) return source_sha.status();
  if (!in.expected_sha256.empty() && *source_sha != in.expected_sha256) {
    return DataLoss(what + ": sha256 " + *source_sha + " differs from the manifest's " +
                    in.expected_sha256);
  }
  return source_sha;
}

// The geographic bounds of `in`: the manifest's, else an OSM source's own
// (an OSM source is validated either way).
StatusOr<std::optional<mtc::v1::Bounds>> GeoBounds(const TopologyInput& in) {
  std::optional<mtc::v1::Bounds> geo = in.geo_bounds;
  if (in.source.kind == SourceKind::kOsm) {
    auto osm_bounds = ValidateOsm(in.source.files[0]);
    if (!osm_bounds.ok()) return osm_bounds.status();
    if (!geo) geo = *osm_bounds;
  }
  return geo;
}

// Imports `in` into `net_path` (the tools' output appended to *log), then
// reads and analyzes the imported network.
StatusOr<TopologyAnalysis> ImportAndAnalyze(const Context& ctx, const TopologyInput& in,
                                            const std::string& what,
                                            const std::optional<mtc::v1::Bounds>& geo,
                                            const std::string& net_path, std::string* log) {
  if (Status st = ImportNetwork(ctx.tools, in.source, net_path, log, ctx.options.tool_timeout_s);
      !st.ok())
    return st;
  auto net = ReadNetwork(net_path);
  if (!net.ok())
    return Status(net.status().code(), what + ": imported network: " + net.status().message());
  TopologyHints hints;
  hints.geo_bounds = geo;
  hints.country = in.country;
  hints.source_label = in.source_label;
  auto analysis = AnalyzeTopology(*net, hints);
  if (!analysis.ok()) {
    return Status(analysis.status().code(), what + ": " + analysis.status().message());
  }
  return analysis;
}

// The topology's record, its scenarios not yet added.
mtc::v1::TopologyBuild TopologyRecord(const Context& ctx, const TopologyInput& in,
                                      const std::string& key, const std::string& source_sha,
                                      const TopologyAnalysis& analysis,
                                      const std::string& net_sha) {
  mtc::v1::TopologyBuild build;
  build.set_topology_id(in.id);
  for (const auto& f : in.source.files) build.add_source_files(f);
  build.set_source_sha256(source_sha);
  build.set_netconvert_options(NetconvertOptionsString());
  build.set_sumo_version(ctx.sumo_version);
  build.set_mtc_version(kVersion);
  build.set_build_key(key);
  *build.mutable_stats() = analysis.stats;
  build.set_zone_kind(analysis.zone_kind);
  build.set_net_sha256(net_sha);
  return build;
}

// One scenario per demand level, each with its routes and scenario.json in
// tmp/scenarios/<id>, added to *build (the tools' output appended to *log).
Status AddScenarios(const Context& ctx, const TopologyInput& in, const std::string& what,
                    const TopologyAnalysis& analysis, const std::string& net_tmp,
                    const std::string& net_sha, const fs::path& tmp, std::string* log,
                    mtc::v1::TopologyBuild* build) {
  std::error_code ec;
  for (uint32_t demand : ctx.options.demands) {
    std::string sid = ScenarioId(in.id, demand);
    fs::path sdir = tmp / "scenarios" / sid;
    fs::create_directories(sdir, ec);
    if (ec) return Unavailable("cannot create " + sdir.string() + ": " + ec.message());
    DemandOptions dopts;
    dopts.veh_per_hour = demand;
    dopts.seed = ScenarioSeed(sid);
    dopts.timeout_s = ctx.options.tool_timeout_s;
    auto demand_result =
        GenerateDemand(ctx.tools, net_tmp, (sdir / kRouteFile).string(), dopts, log);
    if (!demand_result.ok()) {
      return Status(demand_result.status().code(),
                    what + ": " + std::string(demand_result.status().message()));
    }
    auto route_sha = Sha256File((sdir / kRouteFile).string());
    if (!route_sha.ok()) return route_sha.status();
    mtc::v1::Scenario* s = build->add_scenarios();
    s->set_id(sid);
    s->set_topology_id(in.id);
    s->set_demand_veh_h(demand);
    s->set_split(in.split);
    *s->mutable_stats() = analysis.stats;
    s->set_net_path("../../topologies/" + in.id + "/" + kNetFile);
    s->set_route_path(kRouteFile);
    s->set_net_sha256(net_sha);
    s->set_route_sha256(*route_sha);
    s->set_seed(dopts.seed);
    s->set_realized_veh_h(demand_result->realized_veh_h);
    s->set_sumo_version(ctx.sumo_version);
    s->set_netconvert_options(NetconvertOptionsString());
    s->set_dir("scenarios/" + sid);
    if (Status st = WriteFileAtomic((sdir / kScenarioFile).string(), ToJson(*s)); !st.ok())
      return st;
  }
  return Status::Ok();
}

// Moves the built topology `id` from `tmp` into `out`: the old topology goes
// first (so that an interrupted commit is never mistaken for a complete
// build), then the scenarios, then the topology directory with
// topology.json, which marks completion.
Status Commit(const fs::path& out, const fs::path& tmp, const std::string& id,
              const mtc::v1::TopologyBuild& build) {
  std::error_code ec;
  fs::path topo_dir = out / "topologies" / id;
  fs::create_directories(out / "topologies", ec);
  fs::create_directories(out / "scenarios", ec);
  fs::remove_all(topo_dir, ec);
  for (const auto& s : build.scenarios()) {
    fs::path final_dir = out / s.dir();
    fs::remove_all(final_dir, ec);
    fs::rename(tmp / "scenarios" / s.id(), final_dir, ec);
    if (ec)
      return Unavailable("cannot move " + s.id() + " into " + final_dir.string() + ": " +
                         ec.message());
  }
  fs::rename(tmp / "topology", topo_dir, ec);
  if (ec)
    return Unavailable("cannot move topology into " + topo_dir.string() + ": " + ec.message());
  return Status::Ok();
}

// Builds one topology into a private temporary directory, then moves it into
// place. On failure the temporary directory is removed.
StatusOr<mtc::v1::TopologyBuild> BuildOne(const Context& ctx, const TopologyInput& in,
                                          bool* reused) {
  auto start = std::chrono::steady_clock::now();
  *reused = false;
  const std::string& what = in.source.files.empty() ? in.id : in.source.files.back();
  auto source_sha = CheckedSourceSha256(in, what);
  if (!source_sha.ok()) return source_sha.status();
  std::string key = BuildKey(ctx, in, *source_sha);
  if (!ctx.options.force) {
    if (auto previous = Reusable(ctx, key, in)) {
      *reused = true;
      return *previous;
    }
  }
  auto geo = GeoBounds(in);
  if (!geo.ok()) return geo.status();

  const fs::path out(ctx.options.out_dir);
  const fs::path tmp = out / (".tmp-" + in.id + "-" + std::to_string(getpid()));
  std::error_code ec;
  fs::remove_all(tmp, ec);
  auto fail = [&](Status st) -> StatusOr<mtc::v1::TopologyBuild> {
    std::error_code ignored;
    fs::remove_all(tmp, ignored);
    return st;
  };
  fs::create_directories(tmp / "topology", ec);
  if (ec) return fail(Unavailable("cannot create " + tmp.string() + ": " + ec.message()));

  std::string log = "# " + std::string(kPipelineVersion) + ", mtc " + kVersion + ", SUMO " +
                    ctx.sumo_version + "\n# topology " + in.id + ", source sha256 " + *source_sha +
                    "\n# netconvert options: " + NetconvertOptionsString() + "\n";
  const std::string net_tmp = (tmp / "topology" / kNetFile).string();
  auto analysis = ImportAndAnalyze(ctx, in, what, *geo, net_tmp, &log);
  if (!analysis.ok()) return fail(analysis.status());
  auto net_sha = Sha256File(net_tmp);
  if (!net_sha.ok()) return fail(net_sha.status());

  mtc::v1::TopologyBuild build = TopologyRecord(ctx, in, key, *source_sha, *analysis, *net_sha);
  if (Status st = AddScenarios(ctx, in, what, *analysis, net_tmp, *net_sha, tmp, &log, &build);
      !st.ok())
    return fail(st);
  build.set_build_seconds(Seconds(start));
  if (Status st = WriteFileAtomic((tmp / "topology" / kBuildLog).string(), log); !st.ok())
    return fail(st);
  if (Status st = WriteFileAtomic((tmp / "topology" / kTopologyFile).string(), ToJson(build));
      !st.ok())
    return fail(st);
  if (Status st = Commit(out, tmp, in.id, build); !st.ok()) return fail(st);
  fs::remove_all(tmp, ec);
  return build;
}

// Removes `.tmp-*-<pid>` directories of builds whose process is gone.
void RemoveStaleTemporaries(const std::string& out_dir) {
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(out_dir, ec)) {
    std::string name = entry.path().filename().string();
    if (name.rfind(".tmp-", 0) != 0) continue;
    auto dash = name.rfind('-');
    pid_t pid = static_cast<pid_t>(std::atol(name.c_str() + dash + 1));
    if (pid > 0 && (kill(pid, 0) == 0 || errno != ESRCH) && pid != getpid()) continue;
    std::error_code ignored;
    fs::remove_all(entry.path(), ignored);
  }
}

class Progress {
 public:
  Progress(size_t total, bool enabled) : total_(total), enabled_(enabled), tty_(isatty(2) != 0) {}
  void Done(const std::string& id, const char* outcome) {
    if (!enabled_) return;
    std::lock_guard<std::mutex> lock(mu_);
    ++done_;
    constexpr int kWidth = 30;
    int filled = total_ == 0 ? kWidth : static_cast<int>(kWidth * done_ / total_);
    std::string bar(static_cast<size_t>(kWidth + 2), '.');
    bar.front() = '[';
    bar.back() = ']';
    std::fill(bar.begin() + 1, bar.begin() + 1 + filled, '#');
    std::fprintf(stderr, "%s%s %zu/%zu %-8s %s%s", tty_ ? "\r\033[K" : "", bar.c_str(), done_,
                 total_, outcome, id.c_str(), tty_ ? "" : "\n");
    if (tty_ && done_ == total_) std::fprintf(stderr, "\n");
    std::fflush(stderr);
  }

 private:
  std::mutex mu_;
  size_t total_, done_ = 0;
  bool enabled_, tty_;
};

// Split per topology: the given one, else stratified by computed category
// (per category, the lowest-ranked by sha256(id) go to test).
std::map<std::string, mtc::v1::Split> AssignSplits(
    const std::vector<const TopologyInput*>& inputs,
    const std::vector<mtc::v1::TopologyBuild>& builds, const BuildOptions& options) {
  std::map<std::string, mtc::v1::Split> split;
  std::map<int, std::vector<std::pair<std::string, std::string>>> by_category;  // hash, id
  for (size_t i = 0; i < builds.size(); ++i) {
    const TopologyInput& in = *inputs[i];
    if (options.split_policy == "manifest" && in.split != mtc::v1::SPLIT_UNSPECIFIED) {
      split[in.id] = in.split;
    } else {
      by_category[builds[i].stats().category()].push_back({Sha256Hex(in.id), in.id});
    }
  }
  for (auto& [category, members] : by_category) {
    std::sort(members.begin(), members.end());
    size_t test = static_cast<size_t>(std::lround(options.test_fraction * members.size()));
    if (test == 0 && members.size() >= 2 && options.test_fraction > 0) test = 1;
    for (size_t k = 0; k < members.size(); ++k)
      split[members[k].second] = k < test ? mtc::v1::SPLIT_TEST : mtc::v1::SPLIT_TRAIN;
  }
  return split;
}

// Bytes a non-root writer can still write on the filesystem of `dir`, or -1
// when unknown.
int64_t FreeBytes(const std::string& dir) {
  struct statvfs s {};
  if (statvfs(dir.c_str(), &s) != 0) return -1;
  return static_cast<int64_t>(s.f_bavail) * static_cast<int64_t>(s.f_frsize);
}

// A step that fails while the output filesystem is full fails because of
// that, whatever the tool said (a truncated route file "XML error at byte
// N", a randomTrips traceback): name the cause and the path first.
std::string NameDiskFull(const std::string& out_dir, const std::string& id,
                         const std::string& error) {
  const int64_t free = FreeBytes(out_dir);
  const bool full = error.find("No space left on device") != std::string::npos ||
                    error.find("Disk quota exceeded") != std::string::npos ||
                    (free >= 0 && free < (1 << 20));
  if (!full) return error;
  return "no space left on device while writing " + out_dir + " (building " + id + ", " +
         std::to_string(std::max<int64_t>(free, 0)) + " bytes free): " + error;
}

// The request's own checks: an output directory, demand levels, a known
// split policy, no topology id twice.
Status CheckRequest(const std::vector<TopologyInput>& inputs, const BuildOptions& options) {
  if (options.out_dir.empty()) return InvalidArgument("--out: no output directory");
  if (options.demands.empty()) return InvalidArgument("--demands: no demand level");
  if (options.split_policy != "manifest" && options.split_policy != "hash") {
    return InvalidArgument("--split: expected manifest or hash, got '" + options.split_policy +
                           "'");
  }
  std::set<std::string> ids;
  for (const auto& in : inputs) {
    if (!ids.insert(in.id).second) return InvalidArgument("duplicate topology id '" + in.id + "'");
  }
  return Status::Ok();
}

// The options with the SUMO tools found and their version.
StatusOr<Context> MakeContext(const BuildOptions& options) {
  Context ctx;
  ctx.options = options;
  auto tools = FindSumoTools();
  if (!tools.ok()) return tools.status();
  ctx.tools = *tools;
  auto version = SumoVersion(ctx.tools);
  if (!version.ok()) return version.status();
  ctx.sumo_version = *version;
  return ctx;
}

// What BuildAll found for each input: its build (or the previous complete
// one, kept, when it was rejected) or why it was rejected.
struct Outcomes {
  std::vector<std::optional<mtc::v1::TopologyBuild>> results;
  std::vector<std::string> errors;
  std::vector<char> reused, kept;
};

// Builds every input on --jobs threads (0: one per core, at most one per
// input), each reporting to the progress bar.
Outcomes BuildAll(const Context& ctx, const std::vector<TopologyInput>& inputs) {
  const BuildOptions& options = ctx.options;
  Outcomes o;
  o.results.resize(inputs.size());
  o.errors.resize(inputs.size());
  o.reused.assign(inputs.size(), 0);
  o.kept.assign(inputs.size(), 0);
  std::atomic<size_t> next{0};
  Progress progress(inputs.size(), options.progress);
  auto work = [&] {
    for (size_t i = next++; i < inputs.size(); i = next++) {
      bool was_reused = false;
      auto r = BuildOne(ctx, inputs[i], &was_reused);
      if (r.ok()) {
        o.results[i] = std::move(*r);
        o.reused[i] = was_reused;
      } else {
        o.errors[i] = NameDiskFull(options.out_dir, inputs[i].id, r.status().ToString());
        // Bad input loses nothing already stored: a previous complete build
        // of this topology stays in the catalog.
        if (auto previous = PreviousBuild(ctx, inputs[i])) {
          o.results[i] = std::move(*previous);
          o.kept[i] = 1;
        }
      }
      progress.Done(inputs[i].id, r.ok() ? (was_reused ? "reused" : "built") : "REJECTED");
    }
  };
  int jobs = options.jobs > 0 ? options.jobs
                              : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  jobs = std::min<int>(jobs, static_cast<int>(std::max<size_t>(1, inputs.size())));
  std::vector<std::thread> pool;
  for (int j = 0; j < jobs; ++j) pool.emplace_back(work);
  for (auto& t : pool) t.join();
  return o;
}

// Counts the outcomes into *summary; the inputs that have a build (a kept
// previous one included) into *ok_inputs, their builds into *builds.
void Tally(const std::vector<TopologyInput>& inputs, const Outcomes& o, BuildSummary* summary,
           std::vector<const TopologyInput*>* ok_inputs,
           std::vector<mtc::v1::TopologyBuild>* builds) {
  summary->topologies = inputs.size();
  for (size_t i = 0; i < inputs.size(); ++i) {
    if (!o.errors[i].empty()) {
      summary->rejections.push_back(
          {inputs[i].id, inputs[i].source.files.empty() ? "" : inputs[i].source.files.back(),
           o.errors[i], o.kept[i] != 0});
      if (!o.kept[i]) continue;
    } else {
      (o.reused[i] ? summary->reused : summary->built)++;
    }
    ok_inputs->push_back(&inputs[i]);
    builds->push_back(*o.results[i]);
  }
}

// The catalog: the builds' scenarios with their splits (each scenario.json
// rewritten only when it changed), then the existing entries of topologies
// this run did not build, sorted by id.
Status AssembleCatalog(const Context& ctx, const std::vector<const TopologyInput*>& ok_inputs,
                       std::vector<mtc::v1::TopologyBuild>* builds,
                       const mtc::v1::ScenarioCatalog& existing, BuildSummary* summary,
                       mtc::v1::ScenarioCatalog* catalog) {
  const BuildOptions& options = ctx.options;
  auto split = AssignSplits(ok_inputs, *builds, options);
  for (auto& b : *builds) {
    for (auto& s : *b.mutable_scenarios()) {
      s.set_split(split.at(b.topology_id()));
      std::string path = (fs::path(options.out_dir) / s.dir() / kScenarioFile).string();
      std::string json = ToJson(s);
      auto current = ReadFile(path);
      if (!current.ok() || *current != json) MTC_RETURN_IF_ERROR(WriteFileAtomic(path, json));
      (s.split() == mtc::v1::SPLIT_TEST ? summary->test_scenarios : summary->train_scenarios)++;
      *catalog->add_scenarios() = s;
    }
  }
  std::set<std::string> built_topologies;
  for (const auto& b : *builds) built_topologies.insert(b.topology_id());
  for (const auto& s : existing.scenarios()) {
    if (built_topologies.count(s.topology_id())) continue;  // replaced by this run
    *catalog->add_scenarios() = s;
    ++summary->kept_from_catalog;
  }
  std::sort(catalog->mutable_scenarios()->begin(), catalog->mutable_scenarios()->end(),
            [](const mtc::v1::Scenario& a, const mtc::v1::Scenario& b) { return a.id() < b.id(); });
  catalog->set_built_with(std::string("mtc ") + kVersion + ", SUMO " + ctx.sumo_version);
  catalog->set_built_unix_ms(std::chrono::duration_cast<std::chrono::milliseconds>(
                                 std::chrono::system_clock::now().time_since_epoch())
                                 .count());
  summary->scenarios = static_cast<size_t>(catalog->scenarios_size());
  return Status::Ok();
}

// The same entries as the catalog already at `catalog_path` (every input
// rejected, or reused unchanged).
bool SameEntries(const fs::path& catalog_path, const mtc::v1::ScenarioCatalog& existing,
                 const mtc::v1::ScenarioCatalog& catalog) {
  std::error_code ec;
  if (!fs::exists(catalog_path, ec) || existing.scenarios_size() != catalog.scenarios_size())
    return false;
  std::vector<std::string> a, b;
  for (const auto& x : existing.scenarios()) a.push_back(x.SerializeAsString());
  for (const auto& x : catalog.scenarios()) b.push_back(x.SerializeAsString());
  std::sort(a.begin(), a.end());
  std::sort(b.begin(), b.end());
  return a == b;
}

// Writes the catalog, except when it has the same entries as the one there
// (the file stays byte-identical) or has none and there is none.
Status WriteOrKeepCatalog(const BuildOptions& options, bool out_existed,
                          const mtc::v1::ScenarioCatalog& existing,
                          const mtc::v1::ScenarioCatalog& catalog, BuildSummary* summary) {
  std::error_code ec;
  const fs::path catalog_path = fs::path(options.out_dir) / kCatalogFile;
  if (SameEntries(catalog_path, existing, catalog)) {
    summary->catalog_path = catalog_path.string();
  } else if (catalog.scenarios_size() > 0 || fs::exists(catalog_path, ec)) {
    MTC_RETURN_IF_ERROR(WriteCatalog(options.out_dir, catalog));
    summary->catalog_path = catalog_path.string();
  } else if (!out_existed) {
    // Nothing was built: leave nothing behind (the lock file included).
    fs::remove(fs::path(options.out_dir) / ".catalog.lock", ec);
    fs::remove(options.out_dir, ec);
  }
  return Status::Ok();
}

}  // namespace

uint64_t ScenarioSeed(const std::string& scenario_id) {
  std::string hex = Sha256Hex(scenario_id).substr(0, 8);
  return std::stoull(hex, nullptr, 16) & 0x7fffffffULL;
}

StatusOr<BuildSummary> BuildTopologies(const std::vector<TopologyInput>& inputs,
                                       const BuildOptions& options) {
  auto start = std::chrono::steady_clock::now();
  MTC_RETURN_IF_ERROR(CheckRequest(inputs, options));
  auto ctx = MakeContext(options);
  if (!ctx.ok()) return ctx.status();
  std::error_code ec;
  const bool out_existed = fs::exists(options.out_dir, ec);
  fs::create_directories(options.out_dir, ec);
  if (ec) return Unavailable("cannot create " + options.out_dir + ": " + ec.message());
  // One writer at a time; the catalog this run writes is the union of what
  // is there and what it builds (a build, import or synth adds or replaces
  // only its own topologies; --only and --limit restrict what is built).
  auto lock = CatalogLock::Acquire(options.out_dir);
  if (!lock.ok()) return lock.status();
  auto existing = ExistingEntries(options.out_dir);
  if (!existing.ok()) return existing.status();
  RemoveStaleTemporaries(options.out_dir);

  const Outcomes outcomes = BuildAll(*ctx, inputs);
  BuildSummary summary;
  std::vector<const TopologyInput*> ok_inputs;
  std::vector<mtc::v1::TopologyBuild> builds;
  Tally(inputs, outcomes, &summary, &ok_inputs, &builds);

  // Splits, then each scenario.json (rewritten only when it changed) and the catalog.
  mtc::v1::ScenarioCatalog catalog;
  MTC_RETURN_IF_ERROR(AssembleCatalog(*ctx, ok_inputs, &builds, *existing, &summary, &catalog));
  MTC_RETURN_IF_ERROR(WriteOrKeepCatalog(options, out_existed, *existing, catalog, &summary));
  summary.wall_s = Seconds(start);
  return summary;
}

namespace {

// --limit N over sorted ids: every split present gets a share of N in
// proportion to its size (at least one), spread evenly over its ids, so that
// a small build has train and test maps of both kinds, not the first N ids
// (which are all test-*). With N below the number of splits: the first N ids.
std::vector<TopologyInput> SpreadLimit(std::vector<TopologyInput> inputs, size_t limit) {
  std::map<int, std::vector<TopologyInput>> by_split;
  for (auto& in : inputs) by_split[static_cast<int>(in.split)].push_back(std::move(in));
  if (limit < by_split.size()) {
    std::vector<TopologyInput> all;
    for (auto& [_, v] : by_split) all.insert(all.end(), v.begin(), v.end());
    std::sort(all.begin(), all.end(),
              [](const TopologyInput& a, const TopologyInput& b) { return a.id < b.id; });
    all.resize(limit);
    return all;
  }
  const size_t total = inputs.size();
  std::map<int, size_t> quota;
  size_t given = 0;
  for (auto& [split, v] : by_split) {
    quota[split] = std::max<size_t>(1, limit * v.size() / total);
    given += quota[split];
  }
  // Round to exactly `limit`: add to (or take from) the largest splits first.
  while (given != limit) {
    int pick = -1;
    for (auto& [split, v] : by_split) {
      const bool room = given < limit ? quota[split] < v.size() : quota[split] > 1;
      if (room && (pick < 0 || v.size() > by_split[pick].size())) pick = split;
    }
    if (given < limit) {
      ++quota[pick];
      ++given;
    } else {
      --quota[pick];
      --given;
    }
  }
  std::vector<TopologyInput> out;
  for (auto& [split, v] : by_split) {
    const size_t q = quota[split];
    for (size_t j = 0; j < q; ++j) out.push_back(std::move(v[(2 * j + 1) * v.size() / (2 * q)]));
  }
  std::sort(out.begin(), out.end(),
            [](const TopologyInput& a, const TopologyInput& b) { return a.id < b.id; });
  return out;
}

}  // namespace

StatusOr<std::vector<TopologyInput>> BenchmarkInputs(const BenchmarkOptions& options) {
  std::vector<TopologyInput> inputs;
  std::error_code ec;
  if (options.osm_dir.empty()) return InvalidArgument("--osm-dir: no map directory");
  if (!fs::is_directory(options.osm_dir, ec))
    return NotFound(options.osm_dir + ": no such directory");
  auto id_of = [](const std::string& file) {
    for (const char* ext : {".net.xml", ".osm"}) {
      std::string e = ext;
      if (file.size() > e.size() && file.compare(file.size() - e.size(), e.size(), e) == 0)
        return file.substr(0, file.size() - e.size());
    }
    return std::string();
  };
  auto kind_of = [](const std::string& file) {
    return file.size() > 8 && file.compare(file.size() - 8, 8, ".net.xml") == 0 ? SourceKind::kNet
                                                                                : SourceKind::kOsm;
  };
  if (!options.manifest_path.empty()) {
    auto rows = ReadManifest(options.manifest_path);
    if (!rows.ok()) return rows.status();
    for (const auto& r : *rows) {
      TopologyInput in;
      in.id = id_of(r.file);
      if (in.id.empty()) {
        return InvalidArgument(options.manifest_path + ":" + std::to_string(r.line) +
                               ": column 'file': expected a .osm or .net.xml name, got '" + r.file +
                               "'");
      }
      in.source = {kind_of(r.file), {(fs::path(options.osm_dir) / r.file).string()}};
      in.split = r.split;
      in.source_label = r.source_category;
      in.country = r.country;
      in.geo_bounds = r.bounds;
      in.expected_sha256 = r.sha256;
      inputs.push_back(std::move(in));
    }
  } else {
    for (const auto& entry : fs::directory_iterator(options.osm_dir, ec)) {
      std::string name = entry.path().filename().string();
      std::string id = id_of(name);
      if (id.empty() || !entry.is_regular_file()) continue;
      TopologyInput in;
      in.id = id;
      in.source = {kind_of(name), {entry.path().string()}};
      inputs.push_back(std::move(in));
    }
  }
  std::sort(inputs.begin(), inputs.end(),
            [](const TopologyInput& a, const TopologyInput& b) { return a.id < b.id; });
  if (!options.only_regex.empty()) {
    std::regex re;
    try {
      re = std::regex(options.only_regex);
    } catch (const std::regex_error& e) {
      return InvalidArgument("--only: bad regular expression '" + options.only_regex +
                             "': " + e.what());
    }
    std::erase_if(inputs, [&](const TopologyInput& in) { return !std::regex_search(in.id, re); });
  }
  if (options.limit > 0 && inputs.size() > options.limit) inputs = SpreadLimit(std::move(inputs), options.limit);
  if (inputs.empty())
    return InvalidArgument("no map selected (check --manifest, --osm-dir and --only)");
  return inputs;
}

StatusOr<BuildSummary> BuildBenchmark(const BenchmarkOptions& options) {
  auto inputs = BenchmarkInputs(options);
  if (!inputs.ok()) return inputs.status();
  return BuildTopologies(*inputs, options.build);
}

std::string FormatSummary(const BuildSummary& s) {
  char buf[512];
  std::snprintf(buf, sizeof(buf),
                "%zu topologies: %zu built, %zu unchanged, %zu rejected; %zu scenarios (%zu train, "
                "%zu test) in %.1f s\ncatalog: %s (%zu scenarios, %zu of them of other "
                "topologies already there)\n",
                s.topologies, s.built, s.reused, s.rejections.size(),
                s.scenarios - s.kept_from_catalog, s.train_scenarios, s.test_scenarios, s.wall_s,
                s.catalog_path.empty() ? "(none written)" : s.catalog_path.c_str(), s.scenarios,
                s.kept_from_catalog);
  std::string out = buf;
  for (const auto& r : s.rejections) {
    out += "rejected " + r.topology_id + ": " + r.reason +
           (r.previous_kept ? " (its previous build stays in the catalog)" : "") + "\n";
  }
  return out;
}

}  // namespace mtc::scenarios
