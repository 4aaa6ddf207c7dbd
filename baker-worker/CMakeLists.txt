cmake_minimum_required(VERSION 3.20)
project(bakefarm_worker VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# Same inputs, same bytes: no -ffast-math, and no FMA contraction that could differ between
# translation units compiled with different flags.
add_compile_options(-Wall -Wextra -ffp-contract=off)

find_package(embree 3.13 REQUIRED)
find_package(OpenImageIO REQUIRED)
find_package(TBB REQUIRED)
find_package(TinyGLTF REQUIRED)
find_package(tinyobjloader REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(glm REQUIRED)
find_package(GTest REQUIRED)
find_package(CURL REQUIRED)
find_package(OpenSSL REQUIRED)

# Debian's OpenImageIO target names an opencv4 include folder that is not installed.
foreach(prop INTERFACE_INCLUDE_DIRECTORIES INTERFACE_SYSTEM_INCLUDE_DIRECTORIES)
  get_target_property(dirs OpenImageIO::OpenImageIO ${prop})
  if(dirs)
    list(FILTER dirs EXCLUDE REGEX "opencv4")
    set_target_properties(OpenImageIO::OpenImageIO PROPERTIES ${prop} "${dirs}")
  endif()
endforeach()

# src/ is laid out by library, as pbrt-v4's src/pbrt is: util/ (CHECK, log, math, sha256, flags),
# bake/ (the job reader, geometry readers, the Embree scene, lights, samplers, integrators,
# estimators, the tile loop, EXR output), worker/ (the farm daemon: protocol client, blob cache,
# spool, heartbeat, signals) and cmd/ (the bakefarm-worker subcommands). Tests sit beside their
# code (x_test.cpp next to x.cpp). Includes name the folder: #include "bake/scene.h".

add_library(bakefarm_util STATIC
  src/util/log.cpp
  src/util/sha256.cpp
)
target_include_directories(bakefarm_util PUBLIC src)
target_link_libraries(bakefarm_util PUBLIC nlohmann_json::nlohmann_json glm::glm OpenSSL::Crypto)

add_library(bakefarm_bake STATIC
  src/bake/job.cpp
  src/bake/gltf_reader.cpp
  src/bake/obj_reader.cpp
  src/bake/scene.cpp
  src/bake/lights.cpp
  src/bake/integrators.cpp
  src/bake/light_connections.cpp
  src/bake/estimator_registry.cpp
  src/bake/estimators.cpp
  src/bake/guiding.cpp
  src/bake/light_pick.cpp
  src/bake/radiance_cache.cpp
  src/bake/bake.cpp
  src/bake/exr_io.cpp
)
target_compile_definitions(bakefarm_bake PUBLIC BAKEFARM_VERSION="${PROJECT_VERSION}")
target_link_libraries(bakefarm_bake PUBLIC bakefarm_util embree OpenImageIO::OpenImageIO TBB::tbb
  TinyGLTF::TinyGLTF tinyobjloader::tinyobjloader)

# The farm worker daemon (`bakefarm-worker run`): protocol client, blob cache, spool, lease loop.
add_library(bakefarm_worker STATIC
  src/worker/http_client.cpp
  src/worker/protocol.cpp
  src/worker/blob_cache.cpp
  src/worker/spool.cpp
  src/worker/scene_cache.cpp
  src/worker/signals.cpp
  src/worker/heartbeat.cpp
  src/worker/daemon.cpp
)
target_link_libraries(bakefarm_worker PUBLIC bakefarm_bake CURL::libcurl OpenSSL::Crypto)

add_executable(bakefarm-worker src/cmd/main.cpp src/cmd/bake.cpp src/cmd/bench.cpp src/cmd/points.cpp src/cmd/run.cpp)
target_link_libraries(bakefarm-worker PRIVATE bakefarm_bake bakefarm_worker)

enable_testing()
include(GoogleTest)
add_executable(bake_tests
  src/bake/samplers_test.cpp
  src/bake/lights_test.cpp
  src/bake/job_test.cpp
  src/bake/scene_test.cpp
  src/bake/integrators_test.cpp
  src/bake/bake_test.cpp
  src/bake/bake_times_test.cpp
  src/bake/estimators_test.cpp
  src/bake/validity_test.cpp
  src/bake/guiding_test.cpp
  src/bake/light_pick_test.cpp
  src/bake/light_connections_test.cpp
)
target_link_libraries(bake_tests PRIVATE bakefarm_bake GTest::gtest_main)
# The third-party test scenes live beside the project (../shared/scenes).
target_compile_definitions(bake_tests PRIVATE BAKEFARM_SHARED_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../../shared")
gtest_discover_tests(bake_tests DISCOVERY_TIMEOUT 60)

add_executable(worker_tests
  src/worker/http_client_test.cpp
  src/worker/blob_cache_test.cpp
  src/worker/spool_test.cpp
  src/worker/scene_cache_test.cpp
  src/worker/job_fixtures_test.cpp
)
target_link_libraries(worker_tests PRIVATE bakefarm_worker GTest::gtest_main)
# The job documents generated from services/openapi.yaml's job schema, read at run time.
target_compile_definitions(worker_tests PRIVATE
  BAKEFARM_JOB_FIXTURES_DIR="${CMAKE_CURRENT_SOURCE_DIR}/tests/fixtures/jobs")
gtest_discover_tests(worker_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)  # bounds a hang

# The runtime sampler engines copy (../engine, header-only): its unit tests and the
# bakefarm-sample checker that tests/test_sampler_cpp.py compares with the Python sampler.
set(BAKEFARM_ENGINE_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../engine)
add_executable(bakefarm-sample ${BAKEFARM_ENGINE_DIR}/tools/bakefarm_sample.cpp)
target_include_directories(bakefarm-sample PRIVATE ${BAKEFARM_ENGINE_DIR})
target_link_libraries(bakefarm-sample PRIVATE OpenImageIO::OpenImageIO nlohmann_json::nlohmann_json glm::glm)
add_executable(sampler_tests ${BAKEFARM_ENGINE_DIR}/tests/sampler_test.cpp)
target_include_directories(sampler_tests PRIVATE ${BAKEFARM_ENGINE_DIR})
target_link_libraries(sampler_tests PRIVATE glm::glm GTest::gtest_main)
gtest_discover_tests(sampler_tests DISCOVERY_TIMEOUT 60)
