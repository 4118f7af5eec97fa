# FindSUMO: Debian's libsumo (libsumocpp.so, headers in /usr/include/libsumo)
# as the imported target SUMO::libsumocpp. Sets SUMO_FOUND, SUMO_HOME_DIR and
# the tools SUMO_BINARY, SUMO_NETCONVERT, SUMO_DUAROUTER.
find_path(SUMO_INCLUDE_DIR libsumo/libsumo.h PATHS /usr/include /usr/local/include)
find_library(SUMO_LIBRARY NAMES sumocpp PATHS /usr/lib/x86_64-linux-gnu /usr/lib /usr/local/lib)
find_program(SUMO_BINARY sumo)
find_program(SUMO_NETCONVERT netconvert)
find_program(SUMO_DUAROUTER duarouter)
find_path(SUMO_HOME_DIR tools/randomTrips.py PATHS $ENV{SUMO_HOME} /usr/share/sumo NO_DEFAULT_PATH)
include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(SUMO REQUIRED_VARS SUMO_LIBRARY SUMO_INCLUDE_DIR)
if(SUMO_FOUND AND NOT TARGET SUMO::libsumocpp)
  add_library(SUMO::libsumocpp UNKNOWN IMPORTED)
  set_target_properties(SUMO::libsumocpp PROPERTIES
    IMPORTED_LOCATION "${SUMO_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${SUMO_INCLUDE_DIR}")
endif()
# libtracicpp: the same API over TraCI, for sumo-gui (mtc-worker-gui).
find_library(SUMO_TRACI_LIBRARY NAMES tracicpp PATHS /usr/lib/x86_64-linux-gnu /usr/lib /usr/local/lib)
if(SUMO_FOUND AND SUMO_TRACI_LIBRARY AND NOT TARGET SUMO::libtracicpp)
  add_library(SUMO::libtracicpp UNKNOWN IMPORTED)
  set_target_properties(SUMO::libtracicpp PROPERTIES
    IMPORTED_LOCATION "${SUMO_TRACI_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${SUMO_INCLUDE_DIR}")
endif()
mark_as_advanced(SUMO_INCLUDE_DIR SUMO_LIBRARY SUMO_TRACI_LIBRARY)
