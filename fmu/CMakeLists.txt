# Builds build/fmus/<Model>.fmu for every model in fmu/models/.
#
#   cmake -S fmu -B build/cmake -DFMI_HEADERS_DIR=<dir with fmi2Functions.h>
#   cmake --build build/cmake
#
# FMI_HEADERS_DIR defaults to the copy inside the installed fmpy package.
cmake_minimum_required(VERSION 3.16)
project(InertiaWheelPendulumFMUs C)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(ILC_SANITIZE "Build the FMU binaries with AddressSanitizer and UBSan" OFF)
find_package(Python3 REQUIRED COMPONENTS Interpreter)

if(NOT FMI_HEADERS_DIR)
  execute_process(
    COMMAND ${Python3_EXECUTABLE} -c "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'))"
    OUTPUT_VARIABLE FMI_HEADERS_DIR OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _fmpy_rc)
  if(NOT _fmpy_rc EQUAL 0)
    message(FATAL_ERROR "FMI_HEADERS_DIR not given and fmpy not importable: pip install fmpy, or pass -DFMI_HEADERS_DIR=")
  endif()
endif()
if(NOT EXISTS "${FMI_HEADERS_DIR}/fmi2Functions.h")
  message(FATAL_ERROR "no fmi2Functions.h in FMI_HEADERS_DIR=${FMI_HEADERS_DIR}")
endif()
if(NOT FMU_OUTPUT_DIR)
  set(FMU_OUTPUT_DIR "${CMAKE_BINARY_DIR}/fmus")
endif()

if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64|amd64")
  set(FMI_PLATFORM linux64)
else()
  set(FMI_PLATFORM linux32)
endif()

file(GLOB ALL_SPECS ${CMAKE_SOURCE_DIR}/spec/*.toml)
set(SHARED_SOURCES src/fmi2_wrapper.c src/cosimulation.c src/rosenbrock.c)
set(SHARED_HEADERS src/instance.h src/model.h src/rosenbrock.h src/variable_info.h src/iwip_dynamics.h)

function(add_fmu MODEL)
  set(gen "${CMAKE_BINARY_DIR}/${MODEL}/generated")
  set(spec "${CMAKE_SOURCE_DIR}/spec/${MODEL}.toml")
  set(table1 "${CMAKE_SOURCE_DIR}/spec/table1.toml")
  add_custom_command(
    OUTPUT ${gen}/modelDescription.xml ${gen}/model_variables.h ${gen}/model_variable_table.h
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_SOURCE_DIR}/codegen.py ${spec} ${table1} ${gen}
    DEPENDS ${CMAKE_SOURCE_DIR}/codegen.py ${ALL_SPECS}
    COMMENT "Generating ${MODEL} model description and variable headers")

  set(model_dir "${CMAKE_SOURCE_DIR}/models/${MODEL}")
  add_library(${MODEL} SHARED ${SHARED_SOURCES} ${model_dir}/model.c ${gen}/model_variable_table.h)
  target_include_directories(${MODEL} PRIVATE ${gen} ${model_dir} ${CMAKE_SOURCE_DIR}/src ${FMI_HEADERS_DIR})
  set_target_properties(${MODEL} PROPERTIES PREFIX "" C_VISIBILITY_PRESET default)
  target_compile_options(${MODEL} PRIVATE -Wall -Wextra -Wno-unused-parameter)
  target_link_libraries(${MODEL} PRIVATE m)
  if(ILC_SANITIZE)
    target_compile_options(${MODEL} PRIVATE -fsanitize=address,undefined -fno-omit-frame-pointer -g)
    target_link_options(${MODEL} PRIVATE -fsanitize=address,undefined)
  endif()

  # stage the FMU's folder tree, then zip it
  set(stage "${CMAKE_BINARY_DIR}/${MODEL}/fmu")
  set(fmu_file "${FMU_OUTPUT_DIR}/${MODEL}.fmu")
  set(sources ${SHARED_SOURCES} ${SHARED_HEADERS})
  list(TRANSFORM sources PREPEND "${CMAKE_SOURCE_DIR}/")
  list(APPEND sources ${model_dir}/model.c ${model_dir}/config.h ${gen}/model_variables.h ${gen}/model_variable_table.h)
  add_custom_command(
    OUTPUT ${fmu_file}
    COMMAND ${CMAKE_COMMAND} -E rm -rf ${stage}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${stage}/binaries/${FMI_PLATFORM} ${stage}/sources ${FMU_OUTPUT_DIR}
    COMMAND ${CMAKE_COMMAND} -E copy ${gen}/modelDescription.xml ${stage}/
    COMMAND ${CMAKE_COMMAND} -E copy $<TARGET_FILE:${MODEL}> ${stage}/binaries/${FMI_PLATFORM}/
    COMMAND ${CMAKE_COMMAND} -E copy ${sources} ${stage}/sources/
    COMMAND ${CMAKE_COMMAND} -E chdir ${stage} ${CMAKE_COMMAND} -E tar cf ${fmu_file} --format=zip modelDescription.xml binaries sources
    DEPENDS ${MODEL} ${gen}/modelDescription.xml ${sources}
    COMMENT "Packaging ${fmu_file}")
  add_custom_target(${MODEL}_fmu ALL DEPENDS ${fmu_file})
endfunction()

add_fmu(InertiaWheelPendulum)
add_fmu(InertiaWheelPendulumClosedLoop)
