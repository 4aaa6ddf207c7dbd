#include "bake/job.h"

#include "bake/estimator_registry.h"
#include "util/check.h"

#include <gtest/gtest.h>

namespace bakefarm {
namespace {

nlohmann::json valid_job() {
  return nlohmann::json::parse(R"({
    "schema": "bakefarm.job/1", "job_id": "j",
    "zone": {"name": "z", "bounds": {"x0": -8, "z0": -8, "x1": 8, "z1": 8}, "resolution": 16,
             "levels": [1, 3, 6], "geometry": [{"path": "geometry/a.glb"}]},
    "lighting": {"sun": {"direction": [0, 1, 1], "irradiance": [100, 100, 100]},
                 "sky": {"type": "constant", "radiance": [1, 1, 1]}},
    "product": "irradiance", "level": 1, "tile": {"x": 0, "y": 4, "width": 8, "height": 4},
    "samples": 8, "seed": 3, "settings": {"max_bounces": 4}
  })");
}

// The InputError's field for a document with one edit applied.
std::string error_field(const std::function<void(nlohmann::json&)>& edit) {
  nlohmann::json doc = valid_job();
  edit(doc);
  try {
    parse_job(doc, "job.json", "/base");
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("job.json"), std::string::npos) << e.what();
    return e.field();
  }
  return "<accepted>";
}

}  // namespace

TEST(Job, ParsesAValidJob) {
  Job job = parse_job(valid_job(), "job.json", "/base");
  EXPECT_EQ(job.zone.resolution, 16);
  EXPECT_EQ(job.zone.level_size(1), 8);
  EXPECT_EQ(job.zone.geometry[0].path, "/base/geometry/a.glb");
  EXPECT_NEAR(glm::length(job.lighting.sun->direction), 1.0f, 1e-6f);
  EXPECT_EQ(job.settings.max_bounces, 4);
  EXPECT_FALSE(job.settings.include_direct);
}

TEST(Job, ErrorsNameTheField) {
  EXPECT_EQ(error_field([](auto& d) { d["zone"]["resolution"] = 12; }), "zone.resolution");
  EXPECT_EQ(error_field([](auto& d) { d["zone"]["levels"] = {1, 2, 3, 4, 5, 6}; }), "zone.levels");
  EXPECT_EQ(error_field([](auto& d) { d["zone"]["levels"] = {1, 3, 2}; }), "zone.levels");
  EXPECT_EQ(error_field([](auto& d) { d["zone"]["bounds"]["x1"] = -9; }), "zone.bounds.x1");
  EXPECT_EQ(error_field([](auto& d) { d["zone"]["colour"] = 1; }), "zone.colour");
  EXPECT_EQ(error_field([](auto& d) { d["tile"]["width"] = 9; }), "tile.width");
  EXPECT_EQ(error_field([](auto& d) { d["samples"] = 0; }), "samples");
  EXPECT_EQ(error_field([](auto& d) { d["product"] = "light"; }), "product");
  EXPECT_EQ(error_field([](auto& d) { d["lighting"]["sky"]["type"] = "cloudy"; }), "lighting.sky.type");
  EXPECT_EQ(error_field([](auto& d) { d["lighting"]["sun"]["irradiance"] = {1, -1, 1}; }), "lighting.sun.irradiance");
  EXPECT_EQ(error_field([](auto& d) { d["lighting"]["sun"]["direction"] = {0, 0, 0}; }), "lighting.sun.direction");
  EXPECT_EQ(error_field([](auto& d) { d["zone"]["geometry"][0]["pth"] = "x"; }), "zone.geometry[0].pth");
  EXPECT_EQ(error_field([](auto& d) { d.erase("seed"); }), "seed");
  EXPECT_EQ(error_field([](auto& d) { d["product"] = "height"; }), "level");
}

// settings.estimator takes exactly the names of the estimator registry, and a wrong one is
// refused with the list.
TEST(Job, EstimatorNamesComeFromTheRegistry) {
  EXPECT_EQ(estimator_names(), (std::vector<std::string>{"path", "cache", "guided"}));
  nlohmann::json doc = valid_job();
  EXPECT_EQ(parse_job(doc, "job.json", "/base").settings.estimator, "path");  // the default
  doc["settings"]["estimator"] = "cache";
  EXPECT_EQ(parse_job(doc, "job.json", "/base").settings.estimator, "cache");
  doc["settings"]["estimator"] = "photons";
  try {
    parse_job(doc, "job.json", "/base");
    FAIL() << "accepted an estimator that is not registered";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "settings.estimator");
    EXPECT_NE(std::string(e.what()).find("must be path, cache or guided, got 'photons'"), std::string::npos)
        << e.what();
  }
}

// "times": the times of day of one pass, each with the job id its own job would have.
TEST(Job, TimesOfDayReplaceLighting) {
  nlohmann::json doc = valid_job();
  nlohmann::json night = {{"sky", {{"type", "constant"}, {"radiance", {0, 0, 0.01}}}},
                          {"point_lights", {{{"position", {0, 3, 0}}, {"intensity", {5, 5, 5}}}}}};
  doc["times"] = {{{"job_id", "z-noon"}, {"lighting", doc["lighting"]}}, {{"job_id", "z-night"}, {"lighting", night}}};
  doc.erase("lighting");
  Job job = parse_job(doc, "job.json", "/base");
  ASSERT_EQ(job.times.size(), 2u);
  EXPECT_TRUE(job.lighting.sun.has_value());  // the first time's
  EXPECT_EQ(job_lightings(job).size(), 2u);
  Job night_job = time_job(job, 1);
  EXPECT_EQ(night_job.job_id, "z-night");
  EXPECT_TRUE(night_job.times.empty());
  EXPECT_FALSE(night_job.lighting.sun.has_value());
  EXPECT_EQ(night_job.lighting.point_lights.size(), 1u);
  auto with_times = [&](const std::function<void(nlohmann::json&)>& edit) {
    return error_field([&](nlohmann::json& d) {
      d = doc;
      edit(d);
    });
  };
  EXPECT_EQ(with_times([](auto&) {}), "<accepted>");
  EXPECT_EQ(with_times([&](auto& d) { d["lighting"] = night; }), "times");
  EXPECT_EQ(with_times([](auto& d) { d["times"][1]["job_id"] = "z-noon"; }), "times[1].job_id");
  EXPECT_EQ(with_times([](auto& d) { d["times"][1].erase("lighting"); }), "times[1].lighting");
  EXPECT_EQ(with_times([](auto& d) { d["times"][0]["lighting"]["sky"]["type"] = "x"; }), "times[0].lighting.sky.type");
  EXPECT_EQ(with_times([](auto& d) { d["times"] = nlohmann::json::array(); }), "times");
  EXPECT_EQ(with_times([](auto& d) { d["product"] = "ao"; }), "times");
}

}  // namespace bakefarm
