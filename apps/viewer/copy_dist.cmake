# Copies the built viewer page (apps/viewer/dist, from scripts/setup.sh) next to the superpose
# binary as viewer/, where `superpose view` looks for it. Without a built page it says so and
# copies nothing (the C++ build does not need node).
if(EXISTS "${SRC}/index.html" AND EXISTS "${SRC}/viewer.js")
  foreach(f index.html viewer.css viewer.js)
    file(COPY_FILE "${SRC}/${f}" "${DST}/${f}" ONLY_IF_DIFFERENT)
  endforeach()
else()
  message(STATUS "viewer: ${SRC} not built (run scripts/setup.sh); `superpose view` will say so")
endif()
