// Geographic to network coordinates for networks netconvert projected with
// UTM (the default for OSM input): lon/lat -> UTM (WGS84, Snyder's series)
// -> plus the network's netOffset. Pure functions, thread-safe.
#pragma once

#include <string>

#include "common/status.h"
#include "scenarios/net_reader.h"

namespace mtc::scenarios {

// UTM easting/northing (m) of lon/lat (degrees) in `zone` (1..60); northing
// gets the 10,000 km false northing when `south`.
Point LonLatToUtm(double lon, double lat, int zone, bool south);

// Network coordinates of lon/lat. FailedPrecondition when the network is not
// UTM-projected (projParameter "!" or another projection).
StatusOr<Point> LonLatToNet(const NetLocation& location, double lon, double lat);

}  // namespace mtc::scenarios
