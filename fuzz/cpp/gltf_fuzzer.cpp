// gltf_fuzzer.cpp: libFuzzer harness for the worker's geometry loading (docs/fuzzing.md).
//
// Property: Scene::load_file either loads the file or throws InputError (file + field); then the
// Embree scene builds and answers a ray. Any other exception, a crash, an ASan/UBSan report, a
// leak or a hang is a bug. The bytes go through a file because the worker loads by path
// (Scene::load_file, as scene_cache does): a GLB when they start with the "glTF" magic, else a
// .gltf (JSON) file.
#include "bake/scene.h"
#include "util/check.h"

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <unistd.h>

namespace {

// One empty folder per process: a .gltf's relative URIs resolve against it and find nothing.
// Held by a pointer that is never freed, so the exit handler that removes it still sees it.
const std::string& work_dir() {
  static const std::string* dir = [] {
    // fuzz/run.py names a folder it removes afterwards (a crash skips the exit handler)
    const char* given = std::getenv("BAKEFARM_FUZZ_TMP");
    std::string base = given && *given ? given : access("/dev/shm", W_OK) == 0 ? "/dev/shm" : "/tmp";
    auto* d = new std::string(base + "/bakefarm-gltf-fuzz-" + std::to_string(getpid()));
    std::filesystem::create_directories(*d);
    std::atexit([] { std::error_code ignored; std::filesystem::remove_all(work_dir(), ignored); });
    return d;
  }();
  return *dir;
}

std::string write_input(const uint8_t* data, size_t size) {
  const bool glb = size >= 4 && std::memcmp(data, "glTF", 4) == 0;
  std::string path = work_dir() + (glb ? "/input.glb" : "/input.gltf");
  FILE* f = std::fopen(path.c_str(), "wb");
  CHECK(f != nullptr);
  CHECK(size == 0 || std::fwrite(data, 1, size, f) == size);
  CHECK(std::fclose(f) == 0);
  return path;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = write_input(data, size);
  bakefarm::Scene scene;
  try {
    scene.load_file(path);
  } catch (const bakefarm::InputError& e) {
    // The documented refusal: it must name the file it refused.
    CHECK(e.file() == path);
    if (std::getenv("GLTF_FUZZ_VERBOSE")) std::fprintf(stderr, "refused: %s\n", e.what());
    std::remove(path.c_str());
    return 0;
  }
  std::remove(path.c_str());
  scene.commit();
  if (std::getenv("GLTF_FUZZ_VERBOSE"))
    std::fprintf(stderr, "loaded: %zu triangles\n", scene.triangle_count());
  if (!scene.empty()) {
    bakefarm::vec3 lo = scene.bounds_min(), hi = scene.bounds_max();
    bakefarm::vec3 centre = 0.5f * (lo + hi);
    bakefarm::vec3 above(centre.x, hi.y + 1.0f, centre.z);
    (void)scene.intersect(above, bakefarm::vec3(0, -1, 0));
    (void)scene.occluded(above, bakefarm::vec3(0, -1, 0));
  }
  return 0;
}
