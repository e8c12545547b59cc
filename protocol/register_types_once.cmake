# Post-processes a fastddsgen 2.x <stem>TypeObject.cxx so that register<stem>Types() registers the
# TypeObjects once per process. fastddsgen (Debian's 2.x) calls it from the constructor of every
# generated type, and each call re-adds every TypeObject under the factory's mutex: about 0.8 ms
# per default-constructed wire::Reply or wire::Request, several times per request on both sides of
# the wire (docs/benchmark.md, "Where the transport time went"). Usage:
#   cmake -DFILE=<path>/insightmapTypeObject.cxx -DSTEM=insightmap -P register_types_once.cmake
# Fails when the generated code does not hold the function it rewrites, so a fastddsgen upgrade that
# changes it is noticed at build time.
file(READ "${FILE}" text)
set(head "void register${STEM}Types()\n{\n")
string(FIND "${text}" "${head}" at)
if(at EQUAL -1)
  message(FATAL_ERROR "register_types_once: '${FILE}' has no 'void register${STEM}Types()' to wrap")
endif()
string(REPLACE "${head}"
  "static void register${STEM}Types_all();\n\nvoid register${STEM}Types()\n{\n    static std::once_flag once;\n    std::call_once(once, register${STEM}Types_all);\n}\n\nstatic void register${STEM}Types_all()\n{\n"
  text "${text}")
string(REPLACE "#include <utility>\n" "#include <mutex>\n#include <utility>\n" text "${text}")
file(WRITE "${FILE}" "${text}")
