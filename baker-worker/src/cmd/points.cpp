// points.cpp: `bakefarm-worker points`: A (or AO) at exact points, with standard errors, for
// comparisons with other renderers and for the accuracy benchmarks.
#include "bake/estimators.h"
#include "bake/job.h"
#include "bake/scene.h"
#include "cmd/commands.h"
#include "util/check.h"
#include "util/flags.h"

#include <nlohmann/json.hpp>

#include <chrono>
#include <ctime>
#include <cmath>
#include <fstream>
#include <iostream>

namespace bakefarm {
namespace {

const char* kPointsUsage =
    "usage: bakefarm-worker points --job JOB.json --points POINTS.json --out RESULT.json\n"
    "                              [--samples N] [--threads N]\n"
    "\n"
    "Estimates the job's product (irradiance: A(p) in W/m^2; ao: unoccluded fraction) at each\n"
    "point of POINTS.json ({\"points\": [[x, y, z], ...]}) with the job's lighting and settings\n"
    "(estimator, adaptive sampling, sampler), N samples each (default: the job's samples), no\n"
    "area averaging. RESULT.json: {\"points\": [{\"mean\": [r,g,b], \"stderr\": [r,g,b],\n"
    "\"variance\": [r,g,b], \"n\": valid samples, \"taken\": samples drawn, \"valid\": fraction}],\n"
    "\"load_seconds\", \"seconds\" and \"cpu_seconds\" (estimation only, all threads)}. Point i's samples depend only on\n"
    "(seed, product, i), never on threads.\n";

double since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

}  // namespace

int points_main(int argc, char** argv) {
  std::string job_path, points_path, out_path;
  int threads = 0;
  long samples = -1;
  for (Flags flags(argc, argv, "points"); flags.next();) {
    if (flags.help()) {
      std::cout << kPointsUsage;
      return 0;
    } else if (flags.is("--job")) job_path = flags.value();
    else if (flags.is("--points")) points_path = flags.value();
    else if (flags.is("--out")) out_path = flags.value();
    else if (flags.is("--samples")) samples = static_cast<long>(flags.count(1, 1 << 24));
    else if (flags.is("--threads")) threads = static_cast<int>(flags.count(0, 4096));
    else flags.unknown();
  }
  Flags::require(job_path, "--job");
  Flags::require(points_path, "--points");
  Flags::require(out_path, "--out");
  Job job = load_job_file(job_path);
  if (job.product == Product::kHeight) throw InputError(job_path, "product", "points need irradiance or ao");

  std::ifstream in(points_path);
  if (!in) throw InputError(points_path, "", "cannot open the points file");
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(in);
  } catch (const nlohmann::json::parse_error& e) {
    throw InputError(points_path, "", std::string("not valid JSON: ") + e.what());
  }
  const nlohmann::json& list = doc.is_object() && doc.contains("points") ? doc["points"] : doc;
  if (!list.is_array()) throw InputError(points_path, "points", "must be an array of [x, y, z]");
  std::vector<vec3> points;
  for (size_t i = 0; i < list.size(); ++i) {
    const auto& p = list[i];
    if (!p.is_array() || p.size() != 3 || !p[0].is_number() || !p[1].is_number() || !p[2].is_number())
      throw InputError(points_path, "points[" + std::to_string(i) + "]", "must be [x, y, z]");
    vec3 v(p[0].get<float>(), p[1].get<float>(), p[2].get<float>());
    if (!all_finite(v)) throw InputError(points_path, "points[" + std::to_string(i) + "]", "must be finite");
    points.push_back(v);
  }

  ThreadSetup thread_setup(threads);
  auto load_start = std::chrono::steady_clock::now();
  Scene scene;
  for (const auto& g : job.zone.geometry) scene.load_file(g.path);
  scene.commit();
  const double load_seconds = since(load_start);
  const Scene::RayCounts before = Scene::thread_rays();
  auto start = std::chrono::steady_clock::now();
  const std::clock_t cpu_start = std::clock();
  std::vector<PointEstimate> est =
      estimate_points(scene, job, points, samples > 0 ? static_cast<int>(samples) : job.samples);
  const double seconds = since(start);
  const double cpu_seconds = static_cast<double>(std::clock() - cpu_start) / CLOCKS_PER_SEC;
  (void)before;

  nlohmann::json out_points = nlohmann::json::array();
  for (const PointEstimate& e : est) {
    nlohmann::json mean = nlohmann::json::array(), se = nlohmann::json::array(), var = nlohmann::json::array();
    for (int k = 0; k < 3; ++k) {
      mean.push_back(e.mean[k]);
      var.push_back(e.variance[k]);
      se.push_back(e.standard_error[k]);  // from the error batches (bake/adaptive.h)
    }
    out_points.push_back({{"mean", mean},
                          {"stderr", se},
                          {"variance", var},
                          {"n", e.valid},
                          {"taken", e.taken},
                          {"valid", e.taken ? static_cast<double>(e.valid) / e.taken : 0.0}});
  }
  nlohmann::json result = {
      {"schema", "bakefarm.points/1"}, {"job_id", job.job_id}, {"product", product_name(job.product)},
      {"load_seconds", load_seconds},  {"seconds", seconds},   {"cpu_seconds", cpu_seconds},
      {"points", out_points}};
  std::string tmp = out_path + ".tmp";
  {
    std::ofstream f(tmp);
    if (!f) throw InputError(out_path, "", "cannot write the result");
    f << result.dump() << "\n";
  }
  if (std::rename(tmp.c_str(), out_path.c_str()) != 0) throw InputError(out_path, "", "cannot write the result");
  return 0;
}

}  // namespace bakefarm
