find_package(GTest REQUIRED)
include(GoogleTest)

add_library(superpose_test_support STATIC support/fixtures.cpp)
target_include_directories(superpose_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(superpose_test_support PUBLIC superpose::mesh GTest::gtest)
target_compile_definitions(superpose_test_support PUBLIC
  SUPERPOSE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
  SUPERPOSE_DATASETS="${PROJECT_SOURCE_DIR}/datasets"
  SUPERPOSE_BINARY="$<TARGET_FILE:superpose>")

function(superpose_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE superpose_test_support superpose::io superpose::solver superpose::mesh
                        superpose::warnings GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endfunction()

superpose_test(test_mesh mesh/test_decimate.cpp mesh/test_geometry.cpp mesh/test_kdtree.cpp mesh/test_closest_point.cpp mesh/test_rig.cpp mesh/test_facs.cpp mesh/test_parallel.cpp)
superpose_test(test_io io/test_mesh_io.cpp io/test_session_io.cpp io/test_rig_io.cpp)
superpose_test(test_solver solver/test_align.cpp solver/test_fit.cpp solver/test_flow.cpp)
target_link_libraries(test_solver PRIVATE Ceres::ceres)  # the field solve checked against Ceres
superpose_test(test_fit_determinism solver/test_fit_determinism.cpp)  # one thread and two give the same rig
superpose_test(test_report io/test_render.cpp io/test_report.cpp)
superpose_test(test_validate solver/test_validate.cpp)
superpose_test(test_consistency solver/test_consistency.cpp)  # solver::check_identity
superpose_test(test_validate_cli apps/test_validate_cli.cpp)
superpose_test(test_apps apps/test_cli.cpp apps/test_broken_inputs.cpp)
# The fault table of docs/robustness.md: fits and alignments of broken copies of the demo, full disk, Ctrl-C.
superpose_test(test_faults apps/test_faults.cpp)
superpose_test(test_export io/test_export.cpp io/export_test_util.cpp)
superpose_test(test_session_init io/test_session_init.cpp)
superpose_test(test_batch apps/test_batch.cpp ${PROJECT_SOURCE_DIR}/apps/init_folder.cpp ${PROJECT_SOURCE_DIR}/apps/cli.cpp)
target_include_directories(test_batch PRIVATE ${PROJECT_SOURCE_DIR}/apps)

# The rig viewer end to end (tests/apps/test_viewer.mjs): view_fixture writes the ict-demo
# ground-truth rig, `superpose view --port 0` serves it, Playwright drives Debian's chromium.
add_executable(view_fixture apps/view_fixture.cpp io/export_test_util.cpp)
target_link_libraries(view_fixture PRIVATE superpose_test_support superpose::io superpose::mesh superpose::warnings)
add_test(NAME viewer_e2e COMMAND node ${CMAKE_CURRENT_SOURCE_DIR}/apps/test_viewer.mjs
         $<TARGET_FILE:superpose> $<TARGET_FILE:view_fixture> ${CMAKE_CURRENT_BINARY_DIR}/viewer_e2e)
set_tests_properties(viewer_e2e PROPERTIES TIMEOUT 180 SKIP_RETURN_CODE 77)

# Benchmarks: programs that print time and peak memory on a dataset (not run by ctest).
function(superpose_bench name)
  add_executable(${name} bench/${name}.cpp)
  target_link_libraries(${name} PRIVATE superpose::io superpose::solver superpose::mesh superpose::warnings)
endfunction()
superpose_bench(bench_align)
superpose_bench(bench_validate)
# bench_validate renders and writes the report through the apps helper, as the command does.
target_sources(bench_validate PRIVATE ${PROJECT_SOURCE_DIR}/apps/validate_report.cpp)
target_include_directories(bench_validate PRIVATE ${PROJECT_SOURCE_DIR}/apps)
target_compile_definitions(bench_validate PRIVATE SUPERPOSE_VERSION="${PROJECT_VERSION}")
superpose_bench(bench_export)
superpose_bench(bench_fit)
superpose_bench(bench_read)
# A benchmark given a missing dataset or a malformed option says so and exits non-zero (no abort).
foreach(b bench_align bench_validate bench_fit bench_read)
  add_test(NAME ${b}_bad_dataset COMMAND ${b} ${CMAKE_CURRENT_BINARY_DIR}/no-such-dataset)
  set_tests_properties(${b}_bad_dataset PROPERTIES
    PASS_REGULAR_EXPRESSION "^${b}: error: [^\n]*no-such-dataset/session.json: cannot open")
endforeach()
add_test(NAME bench_fit_bad_option COMMAND bench_fit ${CMAKE_CURRENT_BINARY_DIR}/no-such-dataset --set flow)
set_tests_properties(bench_fit_bad_option PROPERTIES PASS_REGULAR_EXPRESSION "^bench_fit: --set flow: expected key=number")
