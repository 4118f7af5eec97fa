# CURVE authentication: in-process server/members/learner over real sockets,
# and the real executables (mtc-server, mtc keygen, mtc) as processes.
mtc_add_gtest(test_auth
  SOURCES auth_test.cc
  LIBS mtc_server mtc_learner mtc_cluster mtc_common
  TIMEOUT 120)
add_dependencies(test_auth mtc mtc-server)
