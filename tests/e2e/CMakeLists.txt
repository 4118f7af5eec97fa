# End-to-end: real mtc-server + mtc-learner + 2 mtc-worker processes, real
# SUMO on synthetic scenarios built by mtc-scenarios, the real mtc client.
if(TARGET mtc AND TARGET mtc-server AND TARGET mtc-worker AND TARGET mtc-learner
   AND TARGET mtc-scenarios)
  add_test(NAME e2e.train_eval_cancel_missing
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e_test.sh $<TARGET_FILE_DIR:mtc>)
  set_tests_properties(e2e.train_eval_cancel_missing PROPERTIES TIMEOUT 600
    ENVIRONMENT "SUMO_HOME=/usr/share/sumo")
endif()

# Members on other hosts (issue 18): network namespaces, members as user
# nobody without access to the server's files. Needs root: skipped (77)
# without.
if(TARGET mtc AND TARGET mtc-server AND TARGET mtc-worker AND TARGET mtc-learner
   AND TARGET mtc-scenarios)
  add_test(NAME e2e.multihost
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/multihost_test.sh $<TARGET_FILE_DIR:mtc>)
  set_tests_properties(e2e.multihost PROPERTIES TIMEOUT 600 SKIP_RETURN_CODE 77
    ENVIRONMENT "SUMO_HOME=/usr/share/sumo")
endif()
