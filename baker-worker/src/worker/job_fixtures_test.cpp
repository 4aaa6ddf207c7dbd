// job_fixtures_test.cpp: the worker's reader of the job document against the fixtures generated
// from services/openapi.yaml's job schema (baker-worker/tests/fixtures/jobs/*.json, written by
// tests/farm/job_fixtures.py), so the protocol and the C++ reader cannot drift apart. The reader
// is what a lease goes through: BlobCache::materialize (geometry and sky map by content hash)
// and then parse_job. Every fixture must be accepted and read as its entry of expected.json
// says (the worker's defaults applied); a fixture named invalid_*.json must be refused with an
// InputError. The folder is read at run time: a fixture added later is tested without a
// rebuild, and an empty or missing folder is a failure, not a pass.
#include "bake/job.h"
#include "util/check.h"
#include "util/scratch_dir.h"
#include "worker/blob_cache.h"

#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

namespace bakefarm {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::vector<fs::path> fixtures() {
  std::vector<fs::path> out;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(BAKEFARM_JOB_FIXTURES_DIR, ec))
    if (entry.is_regular_file() && entry.path().extension() == ".json" && entry.path().filename() != "expected.json")
      out.push_back(entry.path());
  std::sort(out.begin(), out.end());
  return out;
}

bool is_sha256(const std::string& s) {
  return s.size() == 64 && std::all_of(s.begin(), s.end(), [](char c) { return std::isxdigit(c) && !std::isupper(c); });
}

// Every well-formed "sha256" of the document gets a blob in the cache, so materialize finds
// the zone's files without a server (a fixture names hashes of files that do not exist here).
void seed_blobs(const json& node, const fs::path& cache) {
  if (node.is_object()) {
    for (auto it = node.begin(); it != node.end(); ++it) {
      if (it.key() == "sha256" && it->is_string() && is_sha256(it->get<std::string>())) {
        fs::create_directories(cache / "blobs");
        std::ofstream(cache / "blobs" / it->get<std::string>()) << "fixture blob";
      }
      seed_blobs(*it, cache);
    }
  } else if (node.is_array()) {
    for (const auto& v : node) seed_blobs(v, cache);
  }
}

// The worker's reading of one fixture, as a lease's job document.
Job read_fixture(const fs::path& path, const fs::path& cache) {
  std::ifstream in(path);
  json leased;
  try {
    leased = json::parse(in);
  } catch (const json::parse_error& e) {
    throw InputError(path.string(), "", std::string("not valid JSON: ") + e.what());
  }
  seed_blobs(leased, cache);
  BlobCache blobs(cache.string());
  json local = blobs.materialize(leased, [](const std::string&, const std::function<void(const char*, size_t)>&) {
    return false;  // every named blob is seeded: a download would be a bug of the test
  });
  return parse_job(local, path.string(), "");
}

// "lighting.point_lights[0].intensity" -> "lighting.point_lights.intensity".
std::string without_indices(const std::string& field) {
  std::string out;
  bool in_index = false;
  for (char c : field) {
    if (c == '[') in_index = true;
    if (!in_index) out += c;
    if (c == ']') in_index = false;
  }
  return out;
}

// invalid_<field>-<what>.json -> <field> (field names have no '-').
std::string field_in_name(const fs::path& file) {
  const std::string stem = file.stem().string().substr(std::string("invalid_").size());
  return stem.substr(0, stem.find('-'));
}

const char* product_of(const Job& job) {
  return product_name(job.product);
}
const char* sky_type(const SkySpec& sky) {
  switch (sky.type) {
    case SkySpec::Type::kConstant: return "constant";
    case SkySpec::Type::kGradient: return "gradient";
    case SkySpec::Type::kEnvmap: return "envmap";
  }
  return "?";
}

// The job as expected.json describes it (tests/farm/job_fixtures.py, expected()).
void expect_read_as(const Job& job, const json& want) {
  EXPECT_EQ(job.job_id, want.at("job_id").get<std::string>());
  EXPECT_STREQ(product_of(job), want.at("product").get<std::string>().c_str());
  EXPECT_EQ(job.level, want.at("level").get<int>());
  EXPECT_EQ(json({job.tile.x, job.tile.y, job.tile.width, job.tile.height}), want.at("tile"));
  EXPECT_EQ(job.samples, want.at("samples").get<int>());
  EXPECT_EQ(job.seed, want.at("seed").get<uint64_t>());
  const json& zone = want.at("zone");
  EXPECT_EQ(job.zone.resolution, zone.at("resolution").get<int>());
  EXPECT_EQ(json(job.zone.levels), zone.at("levels"));
  // Geometry files and their resources, laid out in the zone's folder by materialize.
  ASSERT_FALSE(job.zone.geometry.empty());
  size_t files = 0;
  for (const auto& f : fs::directory_iterator(fs::path(job.zone.geometry[0].path).parent_path()))
    files += f.is_regular_file();
  EXPECT_EQ(files, zone.at("files").get<size_t>());
  const json& lighting = want.at("lighting");
  if (lighting.is_null()) {
    EXPECT_FALSE(job.lighting.sun.has_value());
    EXPECT_TRUE(job.lighting.point_lights.empty() && job.lighting.spot_lights.empty());
  } else {
    EXPECT_EQ(job.lighting.sun.has_value(), lighting.at("sun").get<bool>());
    EXPECT_STREQ(sky_type(job.lighting.sky), lighting.at("sky").get<std::string>().c_str());
    EXPECT_EQ(job.lighting.point_lights.size(), lighting.at("point_lights").get<size_t>());
    EXPECT_EQ(job.lighting.spot_lights.size(), lighting.at("spot_lights").get<size_t>());
  }
  const json& settings = want.at("settings");
  const BakeSettings& s = job.settings;
  EXPECT_EQ(s.max_bounces, settings.at("max_bounces").get<int>());
  EXPECT_EQ(s.include_direct, settings.at("include_direct").get<bool>());
  EXPECT_EQ(s.ao_radius, settings.at("ao_radius").get<double>());
  EXPECT_EQ(s.estimator, settings.at("estimator").get<std::string>());
  EXPECT_EQ(s.target_rel_error, settings.at("target_rel_error").get<double>());
  EXPECT_EQ(s.area_average, settings.at("area_average").get<bool>());
  EXPECT_EQ(s.skip_emissive, settings.at("skip_emissive").get<bool>());
  EXPECT_EQ(s.sampler == SamplerKind::kRandom ? "random" : "sobol", settings.at("sampler").get<std::string>());
}

TEST(JobFixtures, EveryFixtureOfTheSchemaIsReadAsExpectedJsonSays) {
  const std::vector<fs::path> files = fixtures();
  ASSERT_FALSE(files.empty()) << "no job fixtures in " << BAKEFARM_JOB_FIXTURES_DIR
                              << " (python tests/farm/job_fixtures.py writes them from services/openapi.yaml)";
  std::ifstream expected_file(fs::path(BAKEFARM_JOB_FIXTURES_DIR) / "expected.json");
  ASSERT_TRUE(expected_file) << "no expected.json in " << BAKEFARM_JOB_FIXTURES_DIR;
  const json expected = json::parse(expected_file);
  int valid = 0, invalid = 0;
  for (const fs::path& file : files) {
    SCOPED_TRACE(file.string());
    const bool expect_invalid = file.filename().string().rfind("invalid_", 0) == 0;
    const fs::path cache = scratch_dir("job-fixture-" + file.stem().string());
    try {
      Job job = read_fixture(file, cache);
      EXPECT_FALSE(expect_invalid) << "the worker accepted a fixture the schema calls invalid";
      if (!expect_invalid) {
        const std::string name = file.filename().string();
        EXPECT_TRUE(expected.contains(name)) << "expected.json has no entry for " << name;
        if (expected.contains(name)) expect_read_as(job, expected.at(name));
      }
      ++valid;
    } catch (const InputError& e) {
      EXPECT_TRUE(expect_invalid) << "the worker refused a valid fixture: " << e.what();
      // A clear error: it names the field the fixture breaks (invalid_<field>-<what>.json,
      // array indices left out of the name), so the farm's log points at it.
      if (expect_invalid) {
        EXPECT_EQ(without_indices(e.field()), field_in_name(file)) << e.what();
      }
      if (expect_invalid) std::printf("%s: refused as expected: %s\n", file.filename().c_str(), e.what());
      ++invalid;
    }
    fs::remove_all(cache);
  }
  std::printf("%d job fixtures accepted, %d refused\n", valid, invalid);
}

}  // namespace
}  // namespace bakefarm
