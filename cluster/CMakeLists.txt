# mtc_cluster: the member half of the cluster protocol (registration,
# heartbeats, assignments, session tokens), linked by mtc-worker and
# mtc-learner; the server half is server/members.h.
add_library(mtc_cluster STATIC member_agent.cc content_cache.cc transfer.cc)
target_link_libraries(mtc_cluster PUBLIC mtc_common PRIVATE mtc_warnings)
