// mtc-scenarios: builds the benchmark (OSM -> SUMO networks -> demands ->
// catalog), synthetic sets, reports and checks. Thin: parses flags, calls the
// mtc_scenarios library, maps the outcome to an exit code
// (0 ok, 1 error, 2 usage, 3 built with some maps rejected / checks failed).
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <mutex>
#include <sstream>
#include <thread>

#include "common/file_util.h"
#include "common/flags.h"
#include "scenarios/build.h"
#include "scenarios/catalog.h"
#include "scenarios/download.h"
#include "scenarios/manifest.h"
#include "scenarios/report.h"
#include "scenarios/sumo_check.h"
#include "scenarios/synthetic.h"

namespace {

namespace fs = std::filesystem;
using namespace mtc::scenarios;

constexpr const char* kProgram = "mtc-scenarios";

int Fail(const mtc::Status& st) {
  std::cerr << kProgram << ": " << st.ToString() << "\n";
  return 1;
}

// Where the benchmark lives: $MTC_BENCHMARK_DIR, else ../shared/benchmark.
std::string BenchmarkDir() {
  const char* env = std::getenv("MTC_BENCHMARK_DIR");
  return env != nullptr && *env != '\0' ? env : "../shared/benchmark";
}

void AddBuildFlags(mtc::Flags& flags, const std::string& demands) {
  flags.Add("out", "", "catalog directory to build into").Required();
  flags.AddList("demands", demands, "demand levels, veh/h");
  flags.Add("jobs", "0", "topologies built in parallel (0 = number of cores)");
  flags.AddBool("force", false, "rebuild even unchanged topologies");
  flags.AddBool("progress", true, "progress bar on stderr");
  flags.Add("timeout", "300", "seconds per tool run");
}

std::optional<int> ReadBuildFlags(const mtc::Flags& flags, BuildOptions* o) {
  o->out_dir = flags.Get("out");
  o->demands.clear();
  for (const double d : flags.GetNumbers("demands")) {
    if (d <= 0 || d != static_cast<double>(static_cast<uint32_t>(d))) {
      std::cerr << kProgram << ": --demands expects positive integers like 400,1000, got " << d
                << "\n";
      return 2;
    }
    o->demands.push_back(static_cast<uint32_t>(d));
  }
  if (o->demands.empty()) {
    std::cerr << kProgram << ": --demands: no demand level given\n";
    return 2;
  }
  o->jobs = static_cast<int>(flags.GetInt("jobs"));
  o->force = flags.GetBool("force");
  o->progress = flags.GetBool("progress");
  o->tool_timeout_s = flags.GetDouble("timeout");
  return std::nullopt;
}

int ReportBuild(const mtc::StatusOr<BuildSummary>& summary) {
  if (!summary.ok()) return Fail(summary.status());
  std::cout << FormatSummary(*summary);
  return summary->rejections.empty() ? 0 : 3;
}

int Build(int argc, char** argv) {
  mtc::Flags flags(
      kProgram, "mtc-scenarios build --manifest CSV --osm-dir DIR --out DIR [options]",
      "Builds every map of the manifest (or every *.osm / *.net.xml of --osm-dir) into a "
      "scenario catalog: netconvert, topology statistics, four demand levels, catalog.json. "
      "Unchanged topologies are not rebuilt; each topology is built atomically. Exit 3 "
      "when some maps were rejected (the catalog holds the rest).");
  std::string bench = BenchmarkDir();
  flags.Add("manifest", bench + "/MANIFEST.csv", "benchmark manifest (empty: no manifest)");
  flags.Add("osm-dir", bench + "/osm", "directory of the map files");
  flags.Add("only", "", "build only topology ids matching this regular expression");
  flags.Add("limit", "0",
            "build only N topologies, 0 = all (each split gets a share, spread over its ids)");
  flags.Add("split", "manifest",
            "train/test split: manifest (the manifest's) or hash (stratified, deterministic)")
      .Choices({"manifest", "hash"});
  flags.Add("test-fraction", "0.16", "share of topologies per category in test, for --split hash");
  AddBuildFlags(flags, "400,1000,3000,5000");
  if (auto rc = flags.Parse(argc, argv, 2)) return *rc;
  BenchmarkOptions o;
  if (auto rc = ReadBuildFlags(flags, &o.build)) return *rc;
  o.manifest_path = flags.Get("manifest");
  o.osm_dir = flags.Get("osm-dir");
  {
    std::error_code ec;
    if (!fs::is_directory(o.osm_dir, ec)) {
      std::cerr << kProgram << ": --osm-dir " << o.osm_dir
                << ": no such directory (the benchmark's maps: pass --osm-dir DIR and --manifest "
                   "CSV, set $MTC_BENCHMARK_DIR, or fetch them with `mtc-scenarios download`)\n";
      return 2;
    }
  }
  o.only_regex = flags.Get("only");
  o.limit = static_cast<size_t>(flags.GetInt("limit"));
  o.build.split_policy = flags.Get("split");
  o.build.test_fraction = flags.GetDouble("test-fraction");
  return ReportBuild(BuildBenchmark(o));
}

int Import(int argc, char** argv) {
  mtc::Flags flags(kProgram, "mtc-scenarios import --map FILE --out DIR [options]",
                   "Builds one map (.osm or .net.xml) into a catalog directory, as build does.");
  flags.Add("map", "", "the map file").Required();
  flags.Add("split", "train", "split of its scenarios").Choices({"train", "test"});
  AddBuildFlags(flags, "400,1000,3000,5000");
  if (auto rc = flags.Parse(argc, argv, 2)) return *rc;
  BuildOptions o;
  if (auto rc = ReadBuildFlags(flags, &o)) return *rc;
  std::string map = flags.Get("map");
  {
    std::error_code ec;
    const auto st = fs::status(map, ec);
    if (fs::is_directory(st)) {
      return Fail(mtc::InvalidArgument(map + ": is a directory, not a map file (--map names one "
                                             ".osm or .net.xml file)"));
    }
    if (fs::exists(st) && !fs::is_regular_file(st)) {
      return Fail(mtc::InvalidArgument(map + ": not a regular file"));
    }
    if (!fs::exists(st)) return Fail(mtc::NotFound(map + ": no such file"));
  }
  BenchmarkOptions bo;
  bo.build = o;
  fs::path p(map);
  bo.osm_dir = p.parent_path().empty() ? "." : p.parent_path().string();
  auto inputs = BenchmarkInputs(bo);
  if (!inputs.ok()) return Fail(inputs.status());
  std::vector<TopologyInput> one;
  for (auto& in : *inputs)
    if (!in.source.files.empty() && fs::path(in.source.files[0]).filename() == p.filename())
      one.push_back(in);
  if (one.empty()) return Fail(mtc::NotFound(map + ": no such .osm or .net.xml file"));
  one[0].split = ParseSplit(flags.Get("split"));
  auto summary = BuildTopologies(one, o);
  if (summary.ok() && !summary->rejections.empty()) {
    std::cerr << kProgram << ": " << summary->rejections[0].reason << "\n";
    return 1;
  }
  return ReportBuild(summary);
}

int Synth(int argc, char** argv) {
  mtc::Flags flags(
      kProgram, "mtc-scenarios synth --out DIR [--topologies SPEC,...] [options]",
      "Builds synthetic k-leg intersections and roundabouts (plain XML compiled with "
      "netconvert) through the benchmark pipeline. SPEC is KIND:LEGS[:LANES][:SPLIT][:tl], "
      "e.g. roundabout:5:1:test.");
  flags.Add("topologies",
            "intersection:4:1:train,roundabout:4:1:train,intersection:3:1:test,roundabout:4:2:test",
            "comma-separated specs");
  AddBuildFlags(flags, "1000,3000");
  if (auto rc = flags.Parse(argc, argv, 2)) return *rc;
  BuildOptions o;
  if (auto rc = ReadBuildFlags(flags, &o)) return *rc;
  std::vector<SyntheticSpec> specs;
  std::stringstream ss(flags.Get("topologies"));
  std::string item;
  while (std::getline(ss, item, ',')) {
    auto spec = ParseSyntheticSpec(item);
    if (!spec.ok()) return Fail(spec.status());
    specs.push_back(*spec);
  }
  return ReportBuild(BuildSynthetic(specs, o));
}

int Stats(int argc, char** argv) {
  mtc::Flags flags(
      kProgram, "mtc-scenarios stats --catalog DIR [--png FILE] [--markdown FILE]",
      "Prints the paper's Table I row and the Fig. 4 distribution (category, legs, lanes) "
      "of a catalog as Markdown, and plots the distribution with gnuplot.");
  flags.Add("catalog", "", "catalog directory").Required();
  flags.Add("png", "", "plot file (default: <catalog>/report/distribution.png)");
  flags.Add("markdown", "",
            "also write the Markdown here (default: <catalog>/report/benchmark.md)");
  flags.Add("name", "mtc", "row label of the Table I row");
  if (auto rc = flags.Parse(argc, argv, 2)) return *rc;
  std::string dir = flags.Get("catalog");
  if (dir.empty()) {
    std::cerr << kProgram << ": --catalog is required\n";
    return 2;
  }
  auto catalog = LoadCatalog(dir);
  if (!catalog.ok()) return Fail(catalog.status());
  BenchmarkFigures figures = ComputeFigures(*catalog);
  std::string md = FiguresMarkdown(figures, flags.Get("name"));
  std::string md_path =
      flags.Get("markdown").empty() ? dir + "/report/benchmark.md" : flags.Get("markdown");
  std::string png = flags.Get("png").empty() ? dir + "/report/distribution.png" : flags.Get("png");
  md += "\nPlot: " + png + "\n";
  if (mtc::Status st = mtc::WriteFileAtomic(md_path, md); !st.ok()) return Fail(st);
  std::cout << md;
  if (mtc::Status st = PlotFigures(figures, png); !st.ok()) return Fail(st);
  return 0;
}

int Download(int argc, char** argv) {
  mtc::Flags flags(
      kProgram, "mtc-scenarios download --manifest CSV --out DIR [--base-url URL]",
      "Downloads the benchmark maps from their public source (each row's upstream_path "
      "under --base-url) and verifies them against the manifest's sha256. Files already "
      "present with the right checksum are kept.");
  flags.Add("manifest", BenchmarkDir() + "/MANIFEST.csv", "benchmark manifest");
  flags.Add("out", "", "directory for the maps (required)");
  flags.Add("base-url", kDefaultBaseUrl, "URL the upstream paths are relative to");
  flags.Add("only", "", "only files whose name contains this text");
  flags.Add("timeout", "120", "seconds per file");
  flags.AddBool("progress", false, "libcurl's progress meter on stderr");
  if (auto rc = flags.Parse(argc, argv, 2)) return *rc;
  DownloadOptions o;
  o.out_dir = flags.Get("out");
  if (o.out_dir.empty()) {
    std::cerr << kProgram << ": --out is required\n";
    return 2;
  }
  o.base_url = flags.Get("base-url");
  o.timeout_s = flags.GetDouble("timeout");
  o.progress = flags.GetBool("progress");
  auto rows = ReadManifest(flags.Get("manifest"));
  if (!rows.ok()) return Fail(rows.status());
  std::string only = flags.Get("only");
  std::erase_if(*rows, [&](const ManifestRow& r) {
    return !only.empty() && r.file.find(only) == std::string::npos;
  });
  auto summary = DownloadMaps(*rows, o);
  if (!summary.ok()) return Fail(summary.status());
  std::cout << summary->downloaded << " downloaded, " << summary->already_present
            << " already present, " << summary->failures.size() << " failed\n";
  for (const auto& f : summary->failures) std::cout << "failed " << f << "\n";
  return summary->failures.empty() ? 0 : 3;
}

int Check(int argc, char** argv) {
  mtc::Flags flags(
      kProgram, "mtc-scenarios check --catalog DIR [--steps 300] [options]",
      "Loads every selected scenario in the sumo binary and runs it for --steps steps; "
      "each must have vehicles entering and leaving, and its route file must hold its demand "
      "level within --demand-tolerance. Exit 3 when any fails.");
  flags.Add("catalog", "", "catalog directory").Required();
  flags.Add("steps", "300", "simulation steps (1 s)");
  flags.Add("split", "", "train, test or empty (all)");
  flags.Add("category", "", "intersection, roundabout or empty (all)");
  flags.Add("limit", "0", "first N scenarios (by id), 0 = all");
  flags.Add("jobs", "0", "parallel sumo runs (0 = number of cores)");
  flags.Add("demand-tolerance", "0.05",
            "largest share the route file's vehicles per hour may be "
            "off the scenario's level");
  if (auto rc = flags.Parse(argc, argv, 2)) return *rc;
  std::string dir = flags.Get("catalog");
  if (dir.empty()) {
    std::cerr << kProgram << ": --catalog is required\n";
    return 2;
  }
  auto catalog = LoadCatalog(dir);
  if (!catalog.ok()) return Fail(catalog.status());
  auto tools = FindSumoTools();
  if (!tools.ok()) return Fail(tools.status());
  auto selected = Select(*catalog, flags.Get("split"), flags.Get("category"), {}, {},
                         static_cast<uint32_t>(flags.GetInt("limit")));
  std::string work =
      (fs::temp_directory_path() / ("mtc-check-" + std::to_string(getpid()))).string();
  fs::create_directories(work);
  std::atomic<size_t> next{0}, failed{0};
  std::mutex mu;
  uint32_t steps = static_cast<uint32_t>(flags.GetInt("steps"));
  const double tolerance = flags.GetDouble("demand-tolerance");
  auto worker = [&] {
    for (size_t i = next++; i < selected.size(); i = next++) {
      auto demand = CheckDemand(dir, selected[i], tolerance);
      mtc::StatusOr<SumoRunStats> r = demand.ok()
                                          ? CheckScenario(*tools, dir, selected[i], steps, work)
                                          : mtc::StatusOr<SumoRunStats>(demand.status());
      std::lock_guard<std::mutex> lock(mu);
      if (r.ok()) {
        std::printf(
            "ok   %-44s demand %6.0f veh/h entered %5u left %5u waiting %5u teleports %u "
            "(%.1f s)\n",
            selected[i].id().c_str(), *demand, r->inserted, r->arrived, r->waiting, r->teleports,
            r->wall_s);
      } else {
        ++failed;
        std::printf("FAIL %-44s %s\n", selected[i].id().c_str(), r.status().message().c_str());
      }
      std::fflush(stdout);
    }
  };
  int jobs = static_cast<int>(flags.GetInt("jobs"));
  if (jobs <= 0) jobs = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::vector<std::thread> pool;
  for (int j = 0; j < jobs; ++j) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  std::error_code ec;
  fs::remove_all(work, ec);
  std::printf("%zu scenarios checked, %zu failed\n", selected.size(), failed.load());
  return failed == 0 ? 0 : 3;
}

int Remove(int argc, char** argv) {
  mtc::Flags flags(kProgram, "mtc-scenarios remove --catalog DIR ID...",
                   "Removes topologies (by topology id, or the id of one of their scenarios) "
                   "from the catalog and deletes their directories. Builds never remove "
                   "anything: this is the only way entries leave a catalog.");
  flags.Add("catalog", "", "catalog directory").Required();
  if (auto rc = flags.Parse(argc, argv, 2)) return *rc;
  const std::string dir = flags.Get("catalog");
  if (dir.empty() || flags.positional().empty()) {
    std::cerr << kProgram << ": remove needs --catalog DIR and at least one id\n";
    return 2;
  }
  auto removed = RemoveTopologies(dir, flags.positional());
  if (!removed.ok()) return Fail(removed.status());
  for (const auto& id : *removed) std::cout << "removed " << id << "\n";
  return 0;
}

int List(int argc, char** argv) {
  mtc::Flags flags(kProgram,
                   "mtc-scenarios list --catalog DIR [--split S] [--category C] [--format F]",
                   "Lists the scenarios of a catalog: id, topology, category, demand, split, "
                   "legs, incoming lanes.");
  flags.Add("catalog", "", "catalog directory").Required();
  flags.Add("split", "", "train, test or empty (all)");
  flags.Add("category", "", "intersection, roundabout or empty (all)");
  flags.Add("format", "md", "output format").Choices({"md", "csv", "json"});
  if (auto rc = flags.Parse(argc, argv, 2)) return *rc;
  const std::string dir = flags.Get("catalog"), format = flags.Get("format");
  if (dir.empty()) {
    std::cerr << kProgram << ": --catalog is required\n";
    return 2;
  }
  if (format != "md" && format != "csv" && format != "json") {
    std::cerr << kProgram << ": --format must be md, csv or json (got '" << format << "')\n";
    return 2;
  }
  auto catalog = LoadCatalog(dir);
  if (!catalog.ok()) return Fail(catalog.status());
  mtc::v1::ScenarioSelector sel;
  sel.set_split(flags.Get("split"));
  sel.set_category(flags.Get("category"));
  if (auto st = ValidateSelector(*catalog, sel); !st.ok()) return Fail(st);
  const auto selected = Select(*catalog, sel);
  if (format == "json") {
    mtc::v1::ScenarioCatalog out;
    for (const auto& s : selected) *out.add_scenarios() = s;
    std::cout << ToJson(out) << "\n";
    return 0;
  }
  auto category = [](const mtc::v1::Scenario& s) {
    switch (s.stats().category()) {
      case mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION: return "intersection";
      case mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT: return "roundabout";
      default: return "other";
    }
  };
  auto split = [](const mtc::v1::Scenario& s) {
    return s.split() == mtc::v1::SPLIT_TEST ? "test" : s.split() == mtc::v1::SPLIT_TRAIN ? "train" : "-";
  };
  const char* sep = format == "csv" ? "," : " | ";
  if (format == "csv") {
    std::cout << "id,topology,category,demand_veh_h,split,legs,incoming_lanes\n";
  } else {
    std::cout << "| id | topology | category | demand (veh/h) | split | legs | incoming lanes |\n"
              << "| --- | --- | --- | ---: | --- | ---: | ---: |\n";
  }
  for (const auto& s : selected) {
    if (format == "md") std::cout << "| ";
    std::cout << s.id() << sep << s.topology_id() << sep << category(s) << sep
              << s.demand_veh_h() << sep << split(s) << sep << s.stats().legs() << sep
              << s.stats().incoming_lanes();
    std::cout << (format == "md" ? " |\n" : "\n");
  }
  if (format == "md") std::cout << "\n" << selected.size() << " scenarios\n";
  return 0;
}

void PrintTopLevelHelp(std::ostream& os) {
  os << "usage: mtc-scenarios COMMAND [options]\n\n"
        "The mixed-traffic benchmark: real junctions from OpenStreetMap to a SUMO scenario "
        "catalog.\n\n"
        "commands:\n"
        "  build     build the benchmark (manifest + maps) into a catalog, incrementally\n"
        "  import    build one map file into a catalog\n"
        "  synth     build synthetic k-leg intersections and roundabouts\n"
        "  stats     Table I row and Fig. 4 distribution of a catalog (Markdown + PNG)\n"
        "  download  fetch the benchmark maps from their public source, sha256-verified\n"
        "  check     run scenarios in sumo for N steps (vehicles must enter and leave)\n"
        "  list      list a catalog's scenarios (md, csv, json)\n"
        "  remove    remove topologies from a catalog (builds only add or replace)\n\n"
        "Run 'mtc-scenarios COMMAND --help' for a command's options.\n";
}

}  // namespace

int main(int argc, char** argv) {
  std::string command = argc > 1 ? argv[1] : "";
  if (command == "build") return Build(argc, argv);
  if (command == "import") return Import(argc, argv);
  if (command == "synth") return Synth(argc, argv);
  if (command == "stats") return Stats(argc, argv);
  if (command == "download") return Download(argc, argv);
  if (command == "check") return Check(argc, argv);
  if (command == "list") return List(argc, argv);
  if (command == "remove") return Remove(argc, argv);
  if (command.empty() || command.rfind("-", 0) == 0) {
    mtc::Flags flags(kProgram, "mtc-scenarios COMMAND [options]", "");
    if (command == "--help" || command == "-h") {
      PrintTopLevelHelp(std::cout);
      return 0;
    }
    if (auto rc = flags.Parse(argc, argv, 1)) return *rc;
  }
  if (!command.empty()) std::cerr << kProgram << ": unknown command '" << command << "'\n\n";
  PrintTopLevelHelp(std::cerr);
  return 2;
}
