# Live DDS Security checks (issue 19, docs/security.md): keys from scripts/dds-security-keys,
# insightmapd-testengine with --security-dir, clients with identity folders, all on loopback.
# DDS domains 140-143 (docs/development.md): 140 the secure server, 141 the open-domain control of
# the wire capture, 142 start-up failures, 143 a server whose keystore revoked robotB.
insightmap_add_test(test_security
  SOURCES test_security.cpp
  DEPS insightmap::clients opencv_core
  LABELS integration security
  TIMEOUT 180)
target_compile_definitions(test_security PRIVATE
  INSIGHTMAP_CLIENTS_SERVER="${CMAKE_BINARY_DIR}/bin/tests/insightmapd-testengine")
add_dependencies(test_security insightmapd-testengine)
