# Fault tests: real mtc-server + supervised mtc-learner / mtc-worker processes
# on loopback, real SUMO on synthetic scenarios, the real mtc client; one
# CTest per fault (faults_test.sh names them). Heartbeats 200 ms x 10 in the
# script, so a death is noticed within 2 s.
if(TARGET mtc AND TARGET mtc-server AND TARGET mtc-worker AND TARGET mtc-learner
   AND TARGET mtc-scenarios)
  foreach(fault worker_kill learner_kill server_kill server_restart_fast worker_stop disk_full
          store_full store_full_eval)
    add_test(NAME faults.${fault}
             COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/faults_test.sh $<TARGET_FILE_DIR:mtc>
                     ${fault})
    set_tests_properties(faults.${fault} PROPERTIES TIMEOUT 180 SKIP_RETURN_CODE 77
      LABELS faults ENVIRONMENT "SUMO_HOME=/usr/share/sumo")
  endforeach()
endif()

# The load test at a small size: every job finishes, nothing is lost (the
# full-size run and its latency figures: mtc-bench-server-load without flags).
if(TARGET mtc-bench-server-load AND TARGET mtc-server AND TARGET mtc-scenarios)
  add_test(NAME load.server_small
           COMMAND mtc-bench-server-load --clients 20 --jobs 5 --members 4 --submit-ms 20
                   --max-s 60)
  set_tests_properties(load.server_small PROPERTIES TIMEOUT 120 LABELS faults
    ENVIRONMENT "SUMO_HOME=/usr/share/sumo" PASS_REGULAR_EXPRESSION "OK: no job or event lost")
endif()
