add_library(superpose_solver
  src/align.cpp
  src/fit_neutral.cpp
  src/fit_rig.cpp
  src/surface_fit.cpp
  src/validate.cpp
)
add_library(superpose::solver ALIAS superpose_solver)
target_include_directories(superpose_solver PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(superpose_solver
  PUBLIC superpose::mesh
  PRIVATE superpose::warnings Ceres::ceres Threads::Threads)
