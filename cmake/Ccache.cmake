find_program(MTC_CCACHE ccache)
if(MTC_CCACHE)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${MTC_CCACHE})
endif()
