add_library(superpose_mesh
  src/closest_point.cpp
  src/decimate.cpp
  src/facs.cpp
  src/geometry.cpp
  src/kdtree.cpp
  src/laplacian.cpp
  src/markers.cpp
  src/parallel.cpp
  src/rig.cpp
  src/rigid.cpp
  src/session.cpp
  src/topology.cpp
)
add_library(superpose::mesh ALIAS superpose_mesh)
target_include_directories(superpose_mesh PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(superpose_mesh
  PUBLIC Eigen3::Eigen superpose::options
  PRIVATE superpose::warnings flann::flann_cpp OpenMeshCore Threads::Threads)
