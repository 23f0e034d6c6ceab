add_library(superpose_io
  src/atomic_file.cpp
  src/json_util.cpp
  src/markers_io.cpp
  src/mesh_io.cpp
  src/rig_io.cpp
  src/session_io.cpp
  src/session_init.cpp
  src/render.cpp
  src/report.cpp
  src/export_common.cpp
  src/export_gltf.cpp
  src/gltf_read.cpp
  src/export_blender.cpp
  src/export_maya.cpp
)
add_library(superpose::io ALIAS superpose_io)
target_include_directories(superpose_io PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(superpose_io
  PUBLIC superpose::mesh nlohmann_json::nlohmann_json
  PRIVATE superpose::warnings ${OpenCV_LIBS})
