# libFuzzer targets for the readers (SUPERPOSE_FUZZ=ON, clang). scripts/fuzz.sh configures build-fuzz,
# builds a seed corpus from datasets/ict-demo and runs each target for a bounded time.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "SUPERPOSE_FUZZ needs clang (-DCMAKE_CXX_COMPILER=clang++)")
endif()

# Coverage instrumentation and ASan/UBSan on the code under test, the fuzzer's main on the targets.
set(SUPERPOSE_FUZZ_SANITIZERS "address,undefined" CACHE STRING "Sanitizers of the fuzz build")
foreach(lib superpose_io superpose_mesh)
  target_compile_options(${lib} PRIVATE -fsanitize=fuzzer-no-link,${SUPERPOSE_FUZZ_SANITIZERS}
                         -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
endforeach()

function(superpose_fuzzer name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE superpose::io superpose::mesh superpose::warnings)
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer,${SUPERPOSE_FUZZ_SANITIZERS}
                         -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,${SUPERPOSE_FUZZ_SANITIZERS})
endfunction()

superpose_fuzzer(fuzz_ply)
superpose_fuzzer(fuzz_obj)
superpose_fuzzer(fuzz_markers)
superpose_fuzzer(fuzz_session)
add_custom_target(superpose_fuzzers DEPENDS fuzz_ply fuzz_obj fuzz_markers fuzz_session)
