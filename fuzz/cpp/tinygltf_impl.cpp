// tinygltf's implementation, from the same header Debian builds the worker's libtinygltf.so from,
// compiled here with the fuzzer's instrumentation. Images decode through Debian's libstb.
#define TINYGLTF_IMPLEMENTATION
#include <tiny_gltf.h>
