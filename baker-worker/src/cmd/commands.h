// commands.h: the bakefarm-worker subcommands, one file each in cmd/. Each reads its own flags
// (flags.h) and returns the process exit code; an InputError becomes exit code 2 in main().
#pragma once

namespace bakefarm {

int bake_main(int argc, char** argv);    // bake.cpp: jobs into result EXRs
int bench_main(int argc, char** argv);   // bench.cpp: Embree throughput
int points_main(int argc, char** argv);  // points.cpp: estimates at given points
int run_main(int argc, char** argv);     // run.cpp: the farm worker daemon

}  // namespace bakefarm
