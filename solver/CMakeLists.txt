add_library(superpose_solver
  src/align.cpp
  src/consistency.cpp
  src/fit_neutral.cpp
  src/fit_rig.cpp
  src/flow_prior.cpp
  src/surface_fit.cpp
  src/validate.cpp
)
add_library(superpose::solver ALIAS superpose_solver)
target_include_directories(superpose_solver PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# CHOLMOD (SuiteSparse, Debian libsuitesparse-dev, which Ceres depends on too): the sparse
# Cholesky of the field solves.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
find_library(SUITESPARSECONFIG_LIBRARY suitesparseconfig REQUIRED)
target_include_directories(superpose_solver SYSTEM PRIVATE ${CHOLMOD_INCLUDE_DIR})
target_link_libraries(superpose_solver
  PUBLIC superpose::mesh
  PRIVATE superpose::warnings Ceres::ceres Threads::Threads ${OpenCV_LIBS} ${CHOLMOD_LIBRARY} ${SUITESPARSECONFIG_LIBRARY})
