// Small SUMO networks built by the tests themselves with netconvert.
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

namespace mtc::worker::testing {

inline void WriteText(const std::filesystem::path& p, const std::string& text) {
  std::ofstream f(p);
  f << text;
}

// A fresh directory under the system temp dir, removed by the caller's TempDir.
class TempDir {
 public:
  TempDir() {
    std::string tmpl = (std::filesystem::temp_directory_path() / "mtc-worker-test-XXXXXX").string();
    path_ = mkdtemp(tmpl.data());
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

inline bool RunNetconvert(const std::filesystem::path& dir, const std::string& args) {
  const std::string cmd = std::string("cd '") + dir.string() + "' && " MTC_NETCONVERT " " + args +
                          " --no-turnarounds true > netconvert.log 2>&1";
  return std::system(cmd.c_str()) == 0;
}

// A 4-arm crossing (200 m arms, one lane each way) with a signal in the
// centre; straight flows of `veh_h` vehicles/hour on every arm.
inline void MakeCross(const std::filesystem::path& dir, int veh_h) {
  WriteText(dir / "n.nod.xml", R"(<nodes>
  <node id="C" x="0" y="0" type="traffic_light"/>
  <node id="N" x="0" y="200"/><node id="S" x="0" y="-200"/>
  <node id="E" x="200" y="0"/><node id="W" x="-200" y="0"/>
</nodes>)");
  std::string edges = "<edges>\n";
  for (const char* arm : {"N", "S", "E", "W"}) {
    edges += std::string("  <edge id=\"") + arm + "C\" from=\"" + arm +
             "\" to=\"C\" speed=\"13.89\"/>\n";
    edges += std::string("  <edge id=\"C") + arm + "\" from=\"C\" to=\"" + arm +
             "\" speed=\"13.89\"/>\n";
  }
  edges += "</edges>\n";
  WriteText(dir / "e.edg.xml", edges);
  ASSERT_TRUE(RunNetconvert(dir, "--node-files n.nod.xml --edge-files e.edg.xml -o cross.net.xml"));
  const std::string v = std::to_string(veh_h);
  WriteText(dir / "cross.rou.xml",
            "<routes>\n"
            "  <flow id=\"ns\" begin=\"0\" end=\"3600\" vehsPerHour=\"" +
                v +
                "\" from=\"NC\" to=\"CS\" departSpeed=\"max\"/>\n"
                "  <flow id=\"sn\" begin=\"0\" end=\"3600\" vehsPerHour=\"" +
                v +
                "\" from=\"SC\" to=\"CN\" departSpeed=\"max\"/>\n"
                "  <flow id=\"ew\" begin=\"0\" end=\"3600\" vehsPerHour=\"" +
                v +
                "\" from=\"EC\" to=\"CW\" departSpeed=\"max\"/>\n"
                "  <flow id=\"we\" begin=\"0\" end=\"3600\" vehsPerHour=\"" +
                v +
                "\" from=\"WC\" to=\"CE\" departSpeed=\"max\"/>\n"
                "</routes>\n");
  std::filesystem::remove(dir / "n.nod.xml");
  std::filesystem::remove(dir / "e.edg.xml");
}

// A straight road A -(100 m)- L -(100 m)- B with a signal at L that is red for
// `red_s` seconds and then green; `n` vehicles depart from A every 5 s.
inline void MakeSignalRoad(const std::filesystem::path& dir, int red_s, int n) {
  WriteText(dir / "n.nod.xml", R"(<nodes>
  <node id="A" x="0" y="0"/><node id="L" x="100" y="0" type="traffic_light"/>
  <node id="B" x="200" y="0"/>
</nodes>)");
  WriteText(dir / "e.edg.xml", R"(<edges>
  <edge id="AL" from="A" to="L" speed="10"/><edge id="LB" from="L" to="B" speed="10"/>
</edges>)");
  WriteText(dir / "t.tll.xml",
            "<tlLogics><tlLogic id=\"L\" type=\"static\" programID=\"0\" offset=\"0\">\n"
            "  <phase duration=\"" +
                std::to_string(red_s) +
                "\" state=\"r\"/>\n"
                "  <phase duration=\"10000\" state=\"G\"/>\n</tlLogic></tlLogics>\n");
  ASSERT_TRUE(RunNetconvert(
      dir,
      "--node-files n.nod.xml --edge-files e.edg.xml --tllogic-files t.tll.xml -o road.net.xml"));
  std::string routes = "<routes>\n  <route id=\"r\" edges=\"AL LB\"/>\n";
  for (int i = 0; i < n; ++i) {
    routes += "  <vehicle id=\"v" + std::to_string(i) + "\" route=\"r\" depart=\"" +
              std::to_string(5 * i) + "\" departSpeed=\"max\"/>\n";
  }
  routes += "</routes>\n";
  WriteText(dir / "road.rou.xml", routes);
  for (const char* f : {"n.nod.xml", "e.edg.xml", "t.tll.xml"}) std::filesystem::remove(dir / f);
}

}  // namespace mtc::worker::testing
