# mtc_proto: the cross-process contracts (proto/mtc/v1/*.proto).
file(GLOB MTC_PROTO_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/mtc/v1/*.proto)
add_library(mtc_proto STATIC)
target_sources(mtc_proto PRIVATE ${MTC_PROTO_FILES})
protobuf_generate(TARGET mtc_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
target_include_directories(mtc_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(mtc_proto PUBLIC protobuf::libprotobuf)
set_target_properties(mtc_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)
