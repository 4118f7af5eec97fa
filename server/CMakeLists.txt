# mtc_server: job store (SQLite), scheduler, supervisor; mtc-server.
add_library(mtc_server STATIC job_store.cc supervisor.cc members.cc artifacts.cc server.cc
  client_api.cc cluster_api.cc leases.cc jobs.cc assign.cc periodic_run.cc periodic_eval.cc reports.cc scheduler.cc
  job_log.cc submit_check.cc eval_plan.cc catalog_resolver.cc content.cc)
target_link_libraries(mtc_server
  PUBLIC mtc_common mtc_report mtc_catalog SQLite::SQLite3
  PRIVATE mtc_warnings)

add_executable(mtc-server main.cc)
target_link_libraries(mtc-server PRIVATE mtc_server mtc_warnings)
add_subdirectory(bench)
