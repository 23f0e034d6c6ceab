add_executable(superpose main.cpp cli.cpp commands.cpp cmd_validate.cpp validate_report.cpp cmd_export.cpp
               cmd_view.cpp)
target_sources(superpose PRIVATE cmd_init.cpp cmd_batch.cpp init_folder.cpp)
target_link_libraries(superpose PRIVATE superpose::io superpose::solver superpose::mesh superpose::warnings)
target_compile_definitions(superpose PRIVATE SUPERPOSE_VERSION="${PROJECT_VERSION}")
# The viewer page (apps/viewer/dist, built by scripts/setup.sh) goes next to the binary as viewer/
# at every build; `superpose view` finds it there (docs/viewer.md).
add_custom_target(superpose_viewer_assets ALL
  COMMAND ${CMAKE_COMMAND} -E make_directory $<TARGET_FILE_DIR:superpose>/viewer
  COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_CURRENT_SOURCE_DIR}/viewer/dist -DDST=$<TARGET_FILE_DIR:superpose>/viewer
          -P ${CMAKE_CURRENT_SOURCE_DIR}/viewer/copy_dist.cmake
  COMMENT "viewer assets next to superpose")
add_dependencies(superpose superpose_viewer_assets)
target_compile_definitions(superpose PRIVATE SUPERPOSE_VIEWER_SOURCE_DIST="${CMAKE_CURRENT_SOURCE_DIR}/viewer/dist")
