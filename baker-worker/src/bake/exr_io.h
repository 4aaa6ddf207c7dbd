// exr_io.h: the per-job result file (docs/job-format.md).
#pragma once

#include "bake/bake.h"
#include "bake/job.h"

#include <string>

namespace bakefarm {

// Writes atomically (temporary file, then rename) so a crash never leaves half a result.
void write_tile_exr(const std::string& path, const Job& job, const TileResult& tile);

}  // namespace bakefarm
