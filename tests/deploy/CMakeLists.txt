# Deployment files against the real binaries (tests/deploy/manifests_test.py):
# compose.yaml and the rendered Kubernetes manifests (skipped, exit 77, when
# kubectl is absent), and the members' health probes against a real worker.
# Debian's python3 (its PyYAML); /usr/bin first, as other interpreters on
# PATH may lack the Debian modules.
find_program(MTC_DEBIAN_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
find_program(MTC_DEBIAN_PYTHON3 NAMES python3)
if(MTC_DEBIAN_PYTHON3 AND TARGET mtc AND TARGET mtc-server AND TARGET mtc-worker
   AND TARGET mtc-learner AND TARGET mtc-scenarios)
  set(script ${CMAKE_CURRENT_SOURCE_DIR}/manifests_test.py)
  add_test(NAME deploy.manifests
           COMMAND ${MTC_DEBIAN_PYTHON3} ${script} manifests $<TARGET_FILE_DIR:mtc>)
  set_tests_properties(deploy.manifests PROPERTIES TIMEOUT 120 SKIP_RETURN_CODE 77)
  add_test(NAME deploy.probes COMMAND ${MTC_DEBIAN_PYTHON3} ${script} probes $<TARGET_FILE_DIR:mtc>)
  set_tests_properties(deploy.probes PROPERTIES TIMEOUT 60)
endif()
# Table scripts and model selection stop on a failed or partial evaluation
# (deploy/lib.sh require_complete, deploy/select_snapshot.py): a stand-in mtc.
if(MTC_DEBIAN_PYTHON3)
  add_test(NAME deploy.partial_evaluations
           COMMAND ${MTC_DEBIAN_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/partial_test.py)
  set_tests_properties(deploy.partial_evaluations PROPERTIES TIMEOUT 60)
endif()
