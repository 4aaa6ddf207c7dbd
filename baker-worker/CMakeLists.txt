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

add_library(bake STATIC
  src/job.cpp
  src/scene.cpp
  src/lights.cpp
  src/integrators.cpp
  src/bake.cpp
  src/exr_io.cpp
  src/radiance_cache.cpp
  src/estimators.cpp
  src/scene_cache.cpp
)
target_include_directories(bake PUBLIC src)
target_compile_definitions(bake PUBLIC BAKEFARM_VERSION="${PROJECT_VERSION}")
target_link_libraries(bake PUBLIC embree OpenImageIO::OpenImageIO TBB::tbb TinyGLTF::TinyGLTF
  tinyobjloader::tinyobjloader nlohmann_json::nlohmann_json glm::glm)

# The farm worker daemon (`bakefarm-worker run`): protocol client, blob cache, spool, lease loop.
add_library(worker STATIC
  src/sha256.cpp
  src/log.cpp
  src/http_client.cpp
  src/protocol.cpp
  src/blob_cache.cpp
  src/spool.cpp
  src/daemon.cpp
)
target_link_libraries(worker PUBLIC bake CURL::libcurl OpenSSL::Crypto)

add_executable(bakefarm-worker src/main.cpp src/bench.cpp src/points.cpp)
target_link_libraries(bakefarm-worker PRIVATE bake worker)

enable_testing()
add_executable(bake_tests
  src/samplers_test.cpp
  src/lights_test.cpp
  src/job_test.cpp
  src/scene_test.cpp
  src/integrators_test.cpp
  src/bake_test.cpp
  src/estimators_test.cpp
)
target_link_libraries(bake_tests PRIVATE bake GTest::gtest_main)
# The third-party test scenes live beside the project (../shared/scenes).
target_compile_definitions(bake_tests PRIVATE BAKEFARM_SHARED_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../../shared")
include(GoogleTest)
gtest_discover_tests(bake_tests DISCOVERY_TIMEOUT 60)

add_executable(worker_tests
  src/http_client_test.cpp
  src/blob_cache_test.cpp
  src/spool_test.cpp
  src/scene_cache_test.cpp
)
target_link_libraries(worker_tests PRIVATE worker GTest::gtest_main)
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
