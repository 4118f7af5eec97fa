#include "scenarios/catalog.h"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <set>

#include "common/file_util.h"
#include "scenarios/manifest.h"  // SplitName, ParseSplit

namespace mtc::scenarios {

namespace fs = std::filesystem;

std::string CategoryName(mtc::v1::TopologyCategory category) {
  switch (category) {
    case mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION:
      return "intersection";
    case mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT:
      return "roundabout";
    default:
      return "unspecified";
  }
}

mtc::v1::TopologyCategory ParseCategory(const std::string& name) {
  if (name == "intersection") return mtc::v1::TOPOLOGY_CATEGORY_INTERSECTION;
  if (name == "roundabout") return mtc::v1::TOPOLOGY_CATEGORY_ROUNDABOUT;
  return mtc::v1::TOPOLOGY_CATEGORY_UNSPECIFIED;
}

std::string ScenarioDir(const std::string& catalog_dir, const mtc::v1::Scenario& scenario) {
  return (fs::path(catalog_dir) / scenario.dir()).lexically_normal().string();
}

std::string NetPath(const std::string& catalog_dir, const mtc::v1::Scenario& scenario) {
  return (fs::path(ScenarioDir(catalog_dir, scenario)) / scenario.net_path())
      .lexically_normal()
      .string();
}

std::string RoutePath(const std::string& catalog_dir, const mtc::v1::Scenario& scenario) {
  return (fs::path(ScenarioDir(catalog_dir, scenario)) / scenario.route_path())
      .lexically_normal()
      .string();
}

StatusOr<mtc::v1::ScenarioCatalog> LoadCatalog(const std::string& dir) {
  std::string path = (fs::path(dir) / kCatalogFile).string();
  mtc::v1::ScenarioCatalog catalog;
  MTC_RETURN_IF_ERROR(ReadJsonFile(path, &catalog));
  std::set<std::string> ids;
  for (int i = 0; i < catalog.scenarios_size(); ++i) {
    const auto& s = catalog.scenarios(i);
    std::string where = path + ": scenario " + std::to_string(i) + " ('" + s.id() + "')";
    if (s.id().empty()) return InvalidArgument(where + ": empty id");
    if (!ids.insert(s.id()).second) return InvalidArgument(where + ": duplicate id");
    if (s.topology_id().empty()) return InvalidArgument(where + ": empty topology_id");
    if (s.demand_veh_h() == 0) return InvalidArgument(where + ": demand_veh_h is 0");
    if (s.split() == mtc::v1::SPLIT_UNSPECIFIED) return InvalidArgument(where + ": no split");
    if (s.dir().empty() || s.net_path().empty() || s.route_path().empty()) {
      return InvalidArgument(where + ": dir, net_path and route_path must be set");
    }
    std::error_code ec;
    for (const std::string& file : {NetPath(dir, s), RoutePath(dir, s)}) {
      if (!fs::is_regular_file(file, ec)) return NotFound(where + ": missing file " + file);
    }
  }
  return catalog;
}

Status WriteCatalog(const std::string& dir, const mtc::v1::ScenarioCatalog& catalog) {
  return WriteFileAtomic((fs::path(dir) / kCatalogFile).string(), ToJson(catalog));
}

StatusOr<mtc::v1::ScenarioCatalog> ExistingEntries(const std::string& dir) {
  const std::string path = (fs::path(dir) / kCatalogFile).string();
  mtc::v1::ScenarioCatalog all, kept;
  std::error_code ec;
  if (!fs::exists(path, ec)) return kept;
  if (auto st = ReadJsonFile(path, &all); !st.ok()) {
    return DataLoss(path + " exists but cannot be read (" + st.message() +
                    "); it is left as it is: repair or remove it, then build again");
  }
  for (const auto& s : all.scenarios()) {
    if (s.id().empty() || s.dir().empty() || s.net_path().empty() || s.route_path().empty())
      continue;
    const fs::path d = fs::path(ScenarioDir(dir, s));
    if (fs::is_regular_file(d / "scenario.json", ec) && fs::is_regular_file(NetPath(dir, s), ec) &&
        fs::is_regular_file(RoutePath(dir, s), ec)) {
      *kept.add_scenarios() = s;
    }
  }
  kept.set_built_with(all.built_with());
  kept.set_built_unix_ms(all.built_unix_ms());
  return kept;
}

StatusOr<CatalogLock> CatalogLock::Acquire(const std::string& dir) {
  const std::string path = (fs::path(dir) / ".catalog.lock").string();
  const int fd = open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) return Unavailable("cannot open " + path + ": " + std::strerror(errno));
  if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
    if (errno != EWOULDBLOCK) {
      const int err = errno;
      close(fd);
      return Unavailable("cannot lock " + path + ": " + std::strerror(err));
    }
    char buf[32] = {0};
    const ssize_t n = pread(fd, buf, sizeof(buf) - 1, 0);
    std::string pid = n > 0 ? std::string(buf, static_cast<size_t>(n)) : "unknown";
    pid = pid.substr(0, pid.find('\n'));
    spdlog::warn("{} is being written by another mtc-scenarios (pid {}): waiting for it, then "
                 "merging into what it wrote",
                 dir, pid);
    while (flock(fd, LOCK_EX) != 0) {
      if (errno != EINTR) {
        const int err = errno;
        close(fd);
        return Unavailable("cannot lock " + path + ": " + std::strerror(err));
      }
    }
  }
  const std::string pid = std::to_string(getpid()) + "\n";
  if (ftruncate(fd, 0) != 0 || pwrite(fd, pid.data(), pid.size(), 0) < 0) {
    spdlog::debug("cannot write the pid into {}", path);
  }
  return CatalogLock(fd);
}

CatalogLock::~CatalogLock() {
  if (fd_ >= 0) close(fd_);
}

StatusOr<std::vector<std::string>> RemoveTopologies(const std::string& dir,
                                                    const std::vector<std::string>& ids) {
  auto lock = CatalogLock::Acquire(dir);
  if (!lock.ok()) return lock.status();
  const std::string path = (fs::path(dir) / kCatalogFile).string();
  mtc::v1::ScenarioCatalog catalog;
  MTC_RETURN_IF_ERROR(ReadJsonFile(path, &catalog));
  std::set<std::string> topologies;
  std::vector<std::string> unknown;
  for (const auto& id : ids) {
    bool found = false;
    for (const auto& s : catalog.scenarios()) {
      if (s.topology_id() == id || s.id() == id) {
        topologies.insert(s.topology_id());
        found = true;
      }
    }
    if (!found) unknown.push_back(id);
  }
  if (!unknown.empty()) {
    std::string list;
    for (const auto& u : unknown) list += (list.empty() ? "" : ", ") + u;
    return NotFound(path + " has no topology or scenario " + list + " (nothing was removed)");
  }
  mtc::v1::ScenarioCatalog kept;
  kept.set_built_with(catalog.built_with());
  kept.set_built_unix_ms(catalog.built_unix_ms());
  std::vector<std::string> removed;
  std::vector<fs::path> dirs;
  for (const auto& s : catalog.scenarios()) {
    if (topologies.count(s.topology_id())) {
      removed.push_back(s.id());
      dirs.push_back(ScenarioDir(dir, s));
    } else {
      *kept.add_scenarios() = s;
    }
  }
  // The catalog first: a crash between the two leaves unlisted directories
  // (harmless), never listed ones without files.
  MTC_RETURN_IF_ERROR(WriteCatalog(dir, kept));
  std::error_code ec;
  for (const auto& t : topologies) dirs.push_back(fs::path(dir) / "topologies" / t);
  for (const auto& d : dirs) {
    const fs::path rel = d.lexically_normal().lexically_relative(fs::path(dir).lexically_normal());
    if (rel.empty() || *rel.begin() == "..") continue;  // never outside the catalog
    fs::remove_all(d, ec);
  }
  return removed;
}

std::vector<mtc::v1::Scenario> Select(const mtc::v1::ScenarioCatalog& catalog,
                                      const std::string& split, const std::string& category,
                                      const std::vector<std::string>& ids,
                                      const std::vector<uint32_t>& demands, uint32_t limit) {
  std::set<std::string> wanted(ids.begin(), ids.end());
  std::vector<mtc::v1::Scenario> out;
  for (const auto& s : catalog.scenarios()) {
    if (!wanted.empty()) {
      if (!wanted.count(s.id())) continue;
    } else {
      if (!split.empty() && SplitName(s.split()) != split) continue;
      if (!category.empty() && CategoryName(s.stats().category()) != category) continue;
      if (!demands.empty() &&
          std::find(demands.begin(), demands.end(), s.demand_veh_h()) == demands.end())
        continue;
    }
    out.push_back(s);
  }
  std::sort(out.begin(), out.end(),
            [](const mtc::v1::Scenario& a, const mtc::v1::Scenario& b) { return a.id() < b.id(); });
  if (limit > 0 && out.size() > limit) out.resize(limit);
  return out;
}

std::vector<mtc::v1::Scenario> Select(const mtc::v1::ScenarioCatalog& catalog,
                                      const mtc::v1::ScenarioSelector& selector) {
  return Select(catalog, selector.split(), selector.category(),
                {selector.ids().begin(), selector.ids().end()},
                {selector.demands().begin(), selector.demands().end()}, selector.limit());
}

Status ValidateSelector(const mtc::v1::ScenarioCatalog& catalog,
                        const mtc::v1::ScenarioSelector& selector) {
  if (!selector.split().empty() && ParseSplit(selector.split()) == mtc::v1::SPLIT_UNSPECIFIED) {
    return InvalidArgument("selector.split: expected train, test or empty, got '" +
                           selector.split() + "'");
  }
  if (!selector.category().empty() &&
      ParseCategory(selector.category()) == mtc::v1::TOPOLOGY_CATEGORY_UNSPECIFIED) {
    return InvalidArgument("selector.category: expected intersection, roundabout or empty, got '" +
                           selector.category() + "'");
  }
  std::set<std::string> known;
  for (const auto& s : catalog.scenarios()) known.insert(s.id());
  for (const auto& id : selector.ids()) {
    if (!known.count(id)) return InvalidArgument("selector.ids: unknown scenario '" + id + "'");
  }
  if (Select(catalog, selector).empty()) return InvalidArgument("selector matches no scenario");
  return Status::Ok();
}

StatusOr<PlainScenarioFiles> FindPlainScenarioFiles(const std::string& dir) {
  namespace fs = std::filesystem;
  std::vector<std::string> nets, routes;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    auto ends = [&](const std::string& suffix) {
      return name.size() > suffix.size() &&
             name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0;
    };
    if (ends(".net.xml")) nets.push_back(entry.path().string());
    if (ends(".rou.xml")) routes.push_back(entry.path().string());
  }
  if (nets.size() != 1 || routes.size() != 1) {
    return InvalidArgument("scenario dir " + dir +
                           " has no scenario.json and not exactly one *.net.xml and one *.rou.xml (" +
                           std::to_string(nets.size()) + " nets, " +
                           std::to_string(routes.size()) + " route files)");
  }
  return PlainScenarioFiles{nets[0], routes[0]};
}

}  // namespace mtc::scenarios
