# libFuzzer targets (MTC_FUZZ=ON, clang): envelope decoding and the message
# handlers of server, learner and worker, plus the seed generator. Build
# them alone with `ninja mtc_fuzz` (only the libraries they link are built);
# run them with deploy/fuzz.sh.
foreach(t envelope server learner worker)
  add_executable(fuzz_${t} fuzz_${t}.cc)
  target_include_directories(fuzz_${t} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
endforeach()
target_link_libraries(fuzz_envelope PRIVATE mtc_common)
target_link_libraries(fuzz_server PRIVATE mtc_server)
target_link_libraries(fuzz_learner PRIVATE mtc_learner)
target_link_libraries(fuzz_worker PRIVATE mtc_worker)

add_executable(mtc-fuzz-seeds make_seeds.cc)
target_include_directories(mtc-fuzz-seeds PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(mtc-fuzz-seeds PRIVATE mtc_learner)

add_custom_target(mtc_fuzz DEPENDS fuzz_envelope fuzz_server fuzz_learner fuzz_worker mtc-fuzz-seeds)
