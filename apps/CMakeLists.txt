add_executable(superpose main.cpp cli.cpp commands.cpp cmd_validate.cpp validate_report.cpp cmd_export.cpp)
target_sources(superpose PRIVATE cmd_init.cpp cmd_batch.cpp)
target_link_libraries(superpose PRIVATE superpose::io superpose::solver superpose::mesh superpose::warnings)
target_compile_definitions(superpose PRIVATE SUPERPOSE_VERSION="${PROJECT_VERSION}")
