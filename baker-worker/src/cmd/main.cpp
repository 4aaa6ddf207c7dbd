// main.cpp: bakefarm-worker subcommands: bake | bench | points | run (commands.h).
#include "cmd/commands.h"
#include "util/check.h"

#include <cstring>
#include <iostream>
#include <string>

namespace {

using namespace bakefarm;

const char* kUsage =
    "usage: bakefarm-worker <command> [options]\n"
    "\n"
    "commands:\n"
    "  bake    bake jobs into result EXRs (docs/job-format.md)\n"
    "  bench   measure Embree throughput against the baker's effective ray rate\n"
    "  points  estimate A (or AO) at given points with standard errors\n"
    "  run     the farm worker daemon: lease jobs from a scheduler (docs/protocol.md)\n"
    "\n"
    "`bakefarm-worker <command> --help` describes each command.\n";

}  // namespace

int main(int argc, char** argv) {
  std::ios::sync_with_stdio(true);
  if (argc < 2 || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h")) {
    std::cout << kUsage;
    return argc < 2 ? 2 : 0;
  }
  std::string command = argv[1];
  try {
    if (command == "bake") return bake_main(argc, argv);
    if (command == "bench") return bench_main(argc, argv);
    if (command == "points") return points_main(argc, argv);
    if (command == "run") return run_main(argc, argv);
    std::cerr << "bakefarm-worker: unknown command '" << command << "'\n" << kUsage;
    return 2;
  } catch (const InputError& e) {
    std::cerr << "bakefarm-worker: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "bakefarm-worker: failed: " << e.what() << "\n";
    return 1;
  }
}
