// estimator_registry.cpp: the estimators of irradiance and AO, and the table that registers
// them. A new estimator is a SampleEstimator class and one line in kRegistry.
#include "bake/estimator_registry.h"

#include "bake/guiding.h"
#include "bake/lights.h"
#include "bake/radiance_cache.h"
#include "util/check.h"

namespace bakefarm {

std::vector<std::unique_ptr<Sky>> make_skies(const Job& job) {
  std::vector<std::unique_ptr<Sky>> skies;
  for (const LightingSpec* l : job_lightings(job)) skies.push_back(std::make_unique<Sky>(l->sky));
  return skies;
}
std::vector<const Sky*> sky_pointers(const std::vector<std::unique_ptr<Sky>>& skies) {
  std::vector<const Sky*> out;
  for (const auto& s : skies) out.push_back(s.get());
  return out;
}

namespace {

// The plain path tracer: the unbiased reference, and the default. One path serves every time
// of day of the job (integrators.h).
class PathEstimator : public SampleEstimator {
 public:
  PathEstimator(const Scene& scene, const Job& job)
      : skies_(make_skies(job)), path_(scene, job_lightings(job), sky_pointers(skies_), job.settings) {}
  size_t times() const override { return path_.times(); }
  void values(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream, TimeMask active,
              vec3* out) const override {
    path_.values(p, w, first, stream, active, out);
  }
  bool dropped_values(const vec3& p, SampleStream& stream, TimeMask active, vec3* out) const override {
    if (!path_.samples_at_point()) return false;
    path_.light_at_point(p, stream, active, out);
    return true;
  }
  double watched(const vec3& value) const override { return luminance(value); }

 private:
  std::vector<std::unique_ptr<Sky>> skies_;  // before path_, which holds references to them
  IrradianceIntegrator path_;
};

// Two-pass: one ray, then the cached outgoing radiance of what it hits (radiance_cache.h); with
// several times of day the ray is shared and each time has its own cache.
class CacheEstimator : public SampleEstimator {
 public:
  CacheEstimator(const Scene& scene, const Job& job)
      : include_direct_(job.settings.include_direct),
        skies_(make_skies(job)),
        path_(scene, job_lightings(job), sky_pointers(skies_), job.settings) {
    for (size_t t = 0; t < skies_.size(); ++t) caches_.push_back(shared_radiance_cache(scene, time_job(job, t)));
  }
  size_t times() const override { return caches_.size(); }
  void values(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream, TimeMask active,
              vec3* out) const override {
    const Sample2 u = include_direct_ ? stream.next_2d() : Sample2{0, 0};
    for (TimeMask m = active; m; m &= m - 1) {
      const size_t t = static_cast<size_t>(__builtin_ctzll(m));
      vec3 L = !first.hit ? skies_[t]->radiance(w) : first.back_face ? vec3(0) : caches_[t]->lookup(first);
      vec3 v = kPi * L;
      if (include_direct_) v += path_.direct_at_point(t, p, u);
      out[t] = v;
    }
  }
  double watched(const vec3& value) const override { return luminance(value); }

 private:
  bool include_direct_;
  std::vector<std::unique_ptr<Sky>> skies_;
  IrradianceIntegrator path_;  // for the include_direct term
  std::vector<std::shared_ptr<const RadianceCache>> caches_;
};

// The fraction of directions unoccluded within settings.ao_radius.
class AoEstimator : public SampleEstimator {
 public:
  AoEstimator(const Scene&, const Job& job) : radius_(static_cast<float>(job.settings.ao_radius)) {}
  // The first ray is traced to infinity so that validity is judged exactly as for irradiance.
  void values(const vec3&, const vec3&, const SurfaceHit& first, SampleStream&, TimeMask, vec3* out) const override {
    out[0] = vec3(first.hit && first.t < radius_ ? 0.0f : 1.0f);
  }
  double watched(const vec3& value) const override { return value.x; }
  double watched_range() const override { return 1; }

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
    {Product::kIrradiance, "guided", make_guided_estimator},  // guiding.h: off unless chosen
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
