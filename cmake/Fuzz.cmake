# -DMTC_FUZZ=ON -DCMAKE_CXX_COMPILER=clang++: every target is compiled with
# libFuzzer coverage, AddressSanitizer and UndefinedBehaviorSanitizer, and
# fuzz/ is added (deploy/fuzz.sh makes such a build in ./build-fuzz). The
# normal (gcc) build is unaffected.
option(MTC_FUZZ "Build the libFuzzer targets in fuzz/ (clang only)" OFF)
if(MTC_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "MTC_FUZZ=ON needs clang: -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-O1 -g -fno-omit-frame-pointer -fsanitize=fuzzer-no-link,address,undefined
                      -fno-sanitize-recover=undefined -Wno-unknown-warning-option)
  add_link_options(-fsanitize=address,undefined)
endif()
