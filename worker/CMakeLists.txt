# mtc_worker: the paper's environment on libsumo, baselines, metrics, policy
# inference and the training loop; mtc-worker: its command line.
# mtc_worker_core: everything but the simulator binding (worker/simulator.h
# is the seam), compiled once; mtc_worker holds it with libsumo
# (sumo_sim.cc), mtc_worker_gui with the same file over libtraci driving
# sumo-gui (mtc-worker-gui, run by `mtc-worker rollout --gui`). One archive
# each: serve.cc runs the process's simulator, so the two halves need each other.
find_package(pugixml REQUIRED)
add_library(mtc_worker_core OBJECT
  actions.cc collision_kinds.cc env.cc junction_logic.cc observation.cc reward.cc rollout.cc
  scenario.cc serve.cc shield.cc train_loop.cc)
target_include_directories(mtc_worker_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mtc_worker_core
  PUBLIC mtc_proto mtc_common mtc_cluster mtc_catalog mtc_nn Eigen3::Eigen
  PRIVATE pugixml::pugixml mtc_warnings)

add_library(mtc_worker STATIC sumo_sim.cc $<TARGET_OBJECTS:mtc_worker_core>)
target_include_directories(mtc_worker PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(mtc_worker
  PUBLIC mtc_proto mtc_common mtc_cluster mtc_catalog mtc_nn Eigen3::Eigen
  PRIVATE SUMO::libsumocpp pugixml::pugixml mtc_warnings)

add_executable(mtc-worker main.cc)
target_link_libraries(mtc-worker PRIVATE mtc_worker mtc_common mtc_warnings)

if(TARGET SUMO::libtracicpp)
  add_library(mtc_worker_gui STATIC sumo_sim.cc $<TARGET_OBJECTS:mtc_worker_core>)
  target_compile_definitions(mtc_worker_gui PRIVATE MTC_SUMO_GUI=1)
  target_include_directories(mtc_worker_gui PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(mtc_worker_gui
    PUBLIC mtc_proto mtc_common mtc_cluster mtc_catalog mtc_nn Eigen3::Eigen
    PRIVATE SUMO::libtracicpp pugixml::pugixml mtc_warnings)
  add_executable(mtc-worker-gui main.cc)
  target_compile_definitions(mtc-worker-gui PRIVATE MTC_SUMO_GUI=1)
  target_link_libraries(mtc-worker-gui PRIVATE mtc_worker_gui mtc_common mtc_warnings)
endif()

if(MTC_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
