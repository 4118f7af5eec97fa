# mtc_warnings: link it PRIVATE into every mtc target.
add_library(mtc_warnings INTERFACE)
target_compile_options(mtc_warnings INTERFACE
  -Wall -Wextra -Wpedantic -Wshadow=local -Wnon-virtual-dtor -Wcast-align
  -Woverloaded-virtual -Wimplicit-fallthrough)
option(MTC_WERROR "Treat warnings as errors" OFF)
if(MTC_WERROR)
  target_compile_options(mtc_warnings INTERFACE -Werror)
endif()
