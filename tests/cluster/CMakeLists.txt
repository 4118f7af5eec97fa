# The member's content cache (issue 18): transfers checked chunk by chunk and
# by hash, resumption, eviction, a shared cache directory. A fake fetcher
# here; the real server and sockets in tests/server/security_test.cc and the
# multi-host test (tests/e2e/multihost_test.sh).
mtc_add_gtest(test_cluster
  SOURCES content_cache_test.cc
  LIBS mtc_cluster mtc_common
  TIMEOUT 60)
# The member agent and UploadFile against a stand-in server on loopback
# (issue 26): light heartbeats, upload retries and resumption.
mtc_add_gtest(test_member_agent
  SOURCES member_agent_test.cc
  LIBS mtc_cluster mtc_common
  TIMEOUT 60)
