// estimator_registry.cpp: the estimators of irradiance and AO, and the table that registers
// them. A new estimator is a SampleEstimator class and one line in kRegistry.
#include "bake/estimator_registry.h"

#include "bake/lights.h"
#include "bake/radiance_cache.h"
#include "util/check.h"

namespace bakefarm {
namespace {

// The plain path tracer: the unbiased reference, and the default.
class PathEstimator : public SampleEstimator {
 public:
  PathEstimator(const Scene& scene, const Job& job)
      : sky_(job.lighting.sky), path_(scene, job.lighting, sky_, job.settings) {}
  vec3 value(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream) const override {
    return path_.value(p, w, first, stream);
  }
  double watched(const vec3& value) const override { return luminance(value); }

 private:
  Sky sky_;  // before path_, which holds a reference to it
  IrradianceIntegrator path_;
};

// Two-pass: one ray, then the cached outgoing radiance of what it hits (radiance_cache.h).
class CacheEstimator : public SampleEstimator {
 public:
  CacheEstimator(const Scene& scene, const Job& job)
      : include_direct_(job.settings.include_direct),
        sky_(job.lighting.sky),
        path_(scene, job.lighting, sky_, job.settings),
        cache_(shared_radiance_cache(scene, job)) {}
  vec3 value(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream) const override {
    vec3 L = !first.hit ? sky_.radiance(w) : first.back_face ? vec3(0) : cache_->lookup(first);
    vec3 v = kPi * L;
    if (include_direct_) v += path_.direct_at_point(p, stream);
    return v;
  }
  double watched(const vec3& value) const override { return luminance(value); }

 private:
  bool include_direct_;
  Sky sky_;
  IrradianceIntegrator path_;  // for the include_direct term
  std::shared_ptr<const RadianceCache> cache_;
};

// The fraction of directions unoccluded within settings.ao_radius.
class AoEstimator : public SampleEstimator {
 public:
  AoEstimator(const Scene&, const Job& job) : radius_(static_cast<float>(job.settings.ao_radius)) {}
  // The first ray is traced to infinity so that validity is judged exactly as for irradiance.
  vec3 value(const vec3&, const vec3&, const SurfaceHit& first, SampleStream&) const override {
    return vec3(first.hit && first.t < radius_ ? 0.0f : 1.0f);
  }
  double watched(const vec3& value) const override { return value.x; }

 private:
  float radius_;
};

template <class E>
std::unique_ptr<SampleEstimator> make(const Scene& scene, const Job& job) {
  return std::make_unique<E>(scene, job);
}

// A product with one estimator: it runs whatever settings.estimator says.
constexpr const char* kAnyName = "";

struct Registration {
  Product product;
  const char* name;  // the settings.estimator that chooses it, or kAnyName
  std::unique_ptr<SampleEstimator> (*make)(const Scene&, const Job&);
};

// The registry: one line per estimator.
const Registration kRegistry[] = {
    {Product::kIrradiance, "path", make<PathEstimator>},
    {Product::kIrradiance, "cache", make<CacheEstimator>},
    {Product::kAo, kAnyName, make<AoEstimator>},
};

}  // namespace

const std::vector<std::string>& estimator_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> out;
    for (const Registration& r : kRegistry)
      if (*r.name) out.push_back(r.name);
    return out;
  }();
  return names;
}

std::unique_ptr<SampleEstimator> make_estimator(const Scene& scene, const Job& job) {
  const Registration* any = nullptr;
  for (const Registration& r : kRegistry) {
    if (r.product != job.product) continue;
    if (r.name == job.settings.estimator) return r.make(scene, job);
    if (!*r.name) any = &r;
  }
  CHECK(any != nullptr);
  return any->make(scene, job);
}

}  // namespace bakefarm
