// estimator_registry.h: the sample estimators a job can choose, by name (Mitsuba 3's plugin
// registry, in small): each is a SampleEstimator registered with one line in
// estimator_registry.cpp under its product and the name a job's settings.estimator gives it.
// The job reader accepts exactly the registered names; TexelEstimator (estimators.h) runs the
// one a job chooses.
#pragma once

#include "bake/integrators.h"
#include "bake/job.h"
#include "bake/samplers.h"
#include "bake/scene.h"

#include <memory>
#include <string>
#include <vector>

namespace bakefarm {

// Each time of day's sky of a job (an envmap is loaded once per time), and those skies as the
// pointers IrradianceIntegrator takes.
std::vector<std::unique_ptr<Sky>> make_skies(const Job& job);
std::vector<const Sky*> sky_pointers(const std::vector<std::unique_ptr<Sky>>& skies);

// One valid sample of an irradiance or AO estimator at free-space point p, whose first ray
// along the uniform sphere direction w met `first` (TexelEstimator traces it and judges the
// sample's validity, validity.h); further random numbers from the sample's stream. An
// irradiance job with several times of day (job.times) estimates all of them from one sample:
// out[t] for every time t in `active`, each exactly what a job of that time alone would get.
class SampleEstimator {
 public:
  virtual ~SampleEstimator() = default;
  // How many times of day one sample estimates (1 but for an irradiance job with times).
  virtual size_t times() const { return 1; }
  virtual void values(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream, TimeMask active,
                      vec3* out) const = 0;
  // A sample the validity rule drops still adds the point's own next event of emitters and sky
  // along directions the rule keeps (IrradianceIntegrator::light_at_point) to the texel's sum,
  // not to its valid count: into out[t] for every time in `active`, from the sample's stream.
  // False (out untouched) when the estimator has no such term.
  virtual bool dropped_values(const vec3& /*p*/, SampleStream& /*stream*/, TimeMask /*active*/, vec3* /*out*/) const {
    return false;
  }
  // The value of a sample the adaptive rule watches (adaptive.h): luminance for irradiance,
  // the unoccluded fraction for AO.
  virtual double watched(const vec3& value) const = 0;
  // The most two samples' watched values can differ (AO: 1, each is 0 or 1), the floor of the
  // stated error per valid sample (AdaptiveRule's sample_range); 0: unbounded, no floor.
  virtual double watched_range() const { return 0; }
};

// The names settings.estimator may take, in registration order ("path", "cache").
const std::vector<std::string>& estimator_names();

// The estimator registered for the job's product under its settings.estimator (or the
// product's only one, for a product whose estimator is not chosen by name). CHECKs that there
// is one: parse_job refuses names that are not registered, and height has no sample estimator.
std::unique_ptr<SampleEstimator> make_estimator(const Scene& scene, const Job& job);

}  // namespace bakefarm
