#include "scenarios/geo.h"

#include <cmath>
#include <regex>

namespace mtc::scenarios {

Point LonLatToUtm(double lon, double lat, int zone, bool south) {
  constexpr double kA = 6378137.0;            // WGS84 semi-major axis
  constexpr double kF = 1.0 / 298.257223563;  // WGS84 flattening
  constexpr double kK0 = 0.9996;
  constexpr double kDeg = M_PI / 180.0;
  const double e2 = kF * (2 - kF);
  const double e4 = e2 * e2, e6 = e4 * e2;
  const double ep2 = e2 / (1 - e2);
  const double phi = lat * kDeg;
  const double lambda0 = ((zone - 1) * 6 - 180 + 3) * kDeg;
  const double sin_phi = std::sin(phi), cos_phi = std::cos(phi), tan_phi = std::tan(phi);
  const double n = kA / std::sqrt(1 - e2 * sin_phi * sin_phi);
  const double t = tan_phi * tan_phi;
  const double c = ep2 * cos_phi * cos_phi;
  const double a = cos_phi * (lon * kDeg - lambda0);
  const double m = kA * ((1 - e2 / 4 - 3 * e4 / 64 - 5 * e6 / 256) * phi -
                         (3 * e2 / 8 + 3 * e4 / 32 + 45 * e6 / 1024) * std::sin(2 * phi) +
                         (15 * e4 / 256 + 45 * e6 / 1024) * std::sin(4 * phi) -
                         (35 * e6 / 3072) * std::sin(6 * phi));
  const double a2 = a * a, a3 = a2 * a, a4 = a3 * a, a5 = a4 * a, a6 = a5 * a;
  Point p;
  p.x = kK0 * n * (a + (1 - t + c) * a3 / 6 + (5 - 18 * t + t * t + 72 * c - 58 * ep2) * a5 / 120) +
        500000.0;
  p.y = kK0 * (m + n * tan_phi *
                       (a2 / 2 + (5 - t + 9 * c + 4 * c * c) * a4 / 24 +
                        (61 - 58 * t + t * t + 600 * c - 330 * ep2) * a6 / 720));
  if (south) p.y += 10000000.0;
  return p;
}

StatusOr<Point> LonLatToNet(const NetLocation& location, double lon, double lat) {
  static const std::regex kUtm(R"(\+proj=utm\s+\+zone=([0-9]+))");
  std::smatch m;
  if (!std::regex_search(location.proj_parameter, m, kUtm)) {
    return FailedPrecondition("network is not UTM-projected (projParameter '" +
                              location.proj_parameter + "')");
  }
  int zone = std::stoi(m[1]);
  bool south = location.proj_parameter.find("+south") != std::string::npos;
  Point utm = LonLatToUtm(lon, lat, zone, south);
  return Point{utm.x + location.net_offset.x, utm.y + location.net_offset.y};
}

}  // namespace mtc::scenarios
