// Unit tests of the aiding-source registry: each source parses its own tuning section, configs copy deeply, a rate-driven source runs at its own rate.
#include <cmath>
#include <set>
#include <string>
#include <vector>

#include "ekf_config.hpp"
#include "estimator.hpp"
#include "rs_test.h"

using namespace rigsync;

static void every_source_is_registered_once_with_its_section()
{
    std::set<std::string> sections;
    for (const AidingSourceInfo *s : aiding_sources()) {
        RS_CHECK(s->section && s->defaults && s->parse);
        // only the camera is driven by the estimator itself; every other source brings its runtime
        RS_CHECK((s->kind == AidingKind::fix_event) == (s->create == nullptr));
        RS_CHECK_MSG(sections.insert(s->section).second, "section %s twice", s->section);
    }
    for (const char *want : {"camera", "ins", "zupt_full", "zupt_vertical", "nhc"})
        RS_CHECK_MSG(sections.count(want), "%s not registered", want);
}

static void each_section_lands_in_its_sources_config()
{
    const EstimatorConfig c = config_parse(
        "camera: {median_window: 5, max_latency_s: 0.25}\n"
        "ins: {heading: true, gate_chi2: 9}\n"
        "zupt_full: {window: 30, rate_hz: 5}\n"
        "zupt_vertical: {enabled: false}\n"
        "nhc: {enabled: true, sigma_m_s: 0.07}\n",
        "tune.yaml");
    RS_CHECK(c.aiding.get<CameraAidConfig>().median_window == 5);
    RS_CHECK(c.aiding.get<CameraAidConfig>().max_latency_s == 0.25);
    RS_CHECK(c.aiding.get<InsAidConfig>().heading_enabled && c.aiding.get<InsAidConfig>().gate_chi2 == 9.0);
    RS_CHECK(c.aiding.get<ZuptFullConfig>().window == 30 && c.aiding.get<ZuptFullConfig>().rate_hz == 5.0);
    RS_CHECK(!c.aiding.get<ZuptVerticalConfig>().enabled);
    RS_CHECK(c.aiding.get<NhcConfig>().enabled && c.aiding.get<NhcConfig>().sigma_m_s == 0.07);
    // untouched keys keep the source's defaults
    RS_CHECK(c.aiding.get<NhcConfig>().rate_hz == NhcConfig().rate_hz);
    RS_CHECK(c.aiding.get<CameraAidConfig>().gate_chi2 == CameraAidConfig().gate_chi2);
}

static void unknown_sections_and_keys_name_what_is_known()
{
    std::string e;
    try {
        config_parse("nch: {enabled: true}\n", "tune.yaml");
    } catch (const RigError &x) {
        e = x.what();
    }
    RS_CHECK_MSG(e.find("tune.yaml: nch") != std::string::npos && e.find("nhc") != std::string::npos &&
                     e.find("zupt_full") != std::string::npos,
                 "%s", e.c_str());
    e.clear();
    try {
        config_parse("zupt_full: {windw: 3}\n", "tune.yaml");
    } catch (const RigError &x) {
        e = x.what();
    }
    RS_CHECK_MSG(e.find("zupt_full.windw") != std::string::npos, "%s", e.c_str());
    e.clear();
    try {
        config_parse("nhc: 3\n", "tune.yaml");
    } catch (const RigError &x) {
        e = x.what();
    }
    RS_CHECK_MSG(e.find("nhc") != std::string::npos && e.find("mapping") != std::string::npos, "%s", e.c_str());
}

static void configs_copy_deeply()
{
    EstimatorConfig a;
    EstimatorConfig b = a;
    b.aiding.get<NhcConfig>().enabled = true;
    RS_CHECK(!a.aiding.get<NhcConfig>().enabled && b.aiding.get<NhcConfig>().enabled);
    a = b;
    b.aiding.get<NhcConfig>().enabled = false;
    RS_CHECK(a.aiding.get<NhcConfig>().enabled);
}

// A standing rig at 200 Hz for `samples` IMU samples, a 1 cm fix at each sample index in fix_at; every
// innovation record goes to on_record(sample index, record).
template <class OnRecord>
static void run_standing(const EstimatorConfig &cfg, int samples, std::initializer_list<int> fix_at, OnRecord on_record)
{
    const Rig rig = rig_parse("site: {origin: {lat_deg: 45.0, lon_deg: 5.0, alt_m: 200.0}}\n", "t.yaml");
    Estimator est(cfg, rig);
    std::vector<PoseRecord> poses;
    std::vector<InnovationRecord> innov;
    const int64_t t0 = 1000000000000LL, dt = 5000000;
    for (int i = 0; i < samples; i++) {
        ImuInput in;
        in.t_ns = t0 + i * dt;
        in.dvel_m_s = Vec3(0, 0, 9.80665 * 0.005);
        poses.clear();
        innov.clear();
        est.on_imu(in, poses, innov);
        for (int k : fix_at)
            if (i == k) {
                FixInput f;
                f.t_ns = in.t_ns;
                f.cov_p_m2 = Mat3::Identity() * 1e-4;  // 1 cm, above the 3 mm floor
                est.on_fix(f, innov);
            }
        for (const auto &r : innov)
            on_record(i, r);
    }
}

// One vertical ZUPT every round(imu_rate / rate_hz) samples once the filter runs: its rate is its own.
static void a_rate_driven_source_runs_at_its_own_rate()
{
    for (double rate_hz : {10.0, 40.0}) {
        EstimatorConfig cfg;
        cfg.aiding.get<ZuptFullConfig>().enabled = false;
        cfg.aiding.get<ZuptVerticalConfig>().rate_hz = rate_hz;
        int zupts = 0;
        run_standing(cfg, 400, {10}, [&](int, const InnovationRecord &r) { zupts += r.source == "zupt_vertical"; });
        const int steps = 400 - 11;
        const int every = (int)(200.0 / rate_hz + 0.5);
        RS_CHECK_MSG(std::abs(zupts - steps / every) <= 1, "%g Hz: %d vertical ZUPTs in %d steps", rate_hz, zupts,
                     steps);
    }
}

// camera.pos_sigma_scale multiplies each fix's stated sigma: the same fix with scale 2 has its innovation variance
// grown by 4 R (R = the fix's covariance, above the floor), and the key is parsed from the tuning file.
static void the_fix_noise_scale_multiplies_each_fixs_sigma()
{
    RS_CHECK(
        config_parse("camera: {pos_sigma_scale: 2.5}\n", "tune.yaml").aiding.get<CameraAidConfig>().pos_sigma_scale ==
        2.5);
    double var[2][3] = {};
    for (int k = 0; k < 2; k++) {
        EstimatorConfig cfg;
        cfg.aiding.get<CameraAidConfig>().pos_sigma_scale = k == 0 ? 1.0 : 2.0;
        int fixes = 0;
        run_standing(cfg, 300, {10, 250}, [&](int i, const InnovationRecord &r) {
            if (r.source == "camera" && i == 250) {
                for (int a = 0; a < 3; a++)
                    var[k][a] = r.variance[a];
                fixes++;
            }
        });
        RS_CHECK_MSG(fixes == 1, "scale %d: %d camera records at the second fix", k + 1, fixes);
    }
    // both filters start at the first fix with its (scaled) covariance, so P differs too: S(2) - S(1) is at least
    // the 3 R the scale adds to R, and both are finite
    for (int a = 0; a < 3; a++)
        RS_CHECK_MSG(std::isfinite(var[0][a]) && var[1][a] - var[0][a] >= 3e-4 * 0.999, "axis %d: %g vs %g", a,
                     var[1][a], var[0][a]);
}

int main()
{
    RS_RUN(every_source_is_registered_once_with_its_section);
    RS_RUN(each_section_lands_in_its_sources_config);
    RS_RUN(unknown_sections_and_keys_name_what_is_known);
    RS_RUN(configs_copy_deeply);
    RS_RUN(a_rate_driven_source_runs_at_its_own_rate);
    RS_RUN(the_fix_noise_scale_multiplies_each_fixs_sigma);
    RS_DONE();
}
