# libFuzzer harness for the worker's glTF loading (docs/fuzzing.md).
# Its own project and build dir (build/fuzz): clang with -fsanitize=fuzzer,address,undefined, and
# the worker's scene loading (src/bake: scene, gltf_reader, obj_reader) plus tinygltf compiled from the same Debian header the worker's
# libtinygltf.so is built from, so the parser itself is instrumented too.
#   cmake -S fuzz/cpp -B build/fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ && cmake --build build/fuzz
cmake_minimum_required(VERSION 3.20)
project(bakefarm_fuzz LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "the fuzz harnesses need clang (libFuzzer): -DCMAKE_CXX_COMPILER=clang++")
endif()
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

find_package(embree 3.13 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(glm REQUIRED)
find_package(TBB REQUIRED)
find_package(tinyobjloader REQUIRED)  # Scene::load_file also reads OBJ (not fuzzed here)

set(WORKER_SRC ${CMAKE_CURRENT_SOURCE_DIR}/../../baker-worker/src)
set(SANITIZE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)

add_executable(gltf_fuzzer
  gltf_fuzzer.cpp
  tinygltf_impl.cpp
  ${WORKER_SRC}/bake/scene.cpp
  ${WORKER_SRC}/bake/gltf_reader.cpp
  ${WORKER_SRC}/bake/obj_reader.cpp
)
target_include_directories(gltf_fuzzer PRIVATE ${WORKER_SRC} /usr/include/stb)
target_compile_options(gltf_fuzzer PRIVATE ${SANITIZE} -ffp-contract=off)
target_link_options(gltf_fuzzer PRIVATE ${SANITIZE})
# stb_image comes from Debian's libstb (what the worker's libtinygltf.so links), uninstrumented.
target_link_libraries(gltf_fuzzer PRIVATE embree nlohmann_json::nlohmann_json glm::glm TBB::tbb
  tinyobjloader::tinyobjloader stb)
