# Fault tests: real mtc-server + supervised mtc-learner / mtc-worker processes
# on loopback, real SUMO on synthetic scenarios, the real mtc client; one
# CTest per fault (faults_test.sh names them). Heartbeats 200 ms x 5 in the
# script, so a death is noticed within a second.
if(TARGET mtc AND TARGET mtc-server AND TARGET mtc-worker AND TARGET mtc-learner
   AND TARGET mtc-scenarios)
  foreach(fault worker_kill learner_kill server_kill worker_stop disk_full)
    add_test(NAME faults.${fault}
             COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/faults_test.sh $<TARGET_FILE_DIR:mtc>
                     ${fault})
    set_tests_properties(faults.${fault} PROPERTIES TIMEOUT 180 SKIP_RETURN_CODE 77
      LABELS faults ENVIRONMENT "SUMO_HOME=/usr/share/sumo")
  endforeach()
endif()
