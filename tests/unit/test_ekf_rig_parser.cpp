// Unit tests of the rig file parser: defaults, the example file, and errors that name the key and the file.
#include <string>

#include "rig.hpp"
#include "rs_test.h"

using namespace rigsync;

static std::string rig_error_of(const std::string &text)
{
    try {
        rig_parse(text, "bad.yaml");
    } catch (const RigError &e) {
        return e.what();
    }
    return "";
}

static bool contains(const std::string &s, const std::string &part) { return s.find(part) != std::string::npos; }

static void rig_with_only_origin_takes_documented_defaults()
{
    Rig r = rig_parse("site: {origin: {lat_deg: 45.0, lon_deg: 5.0, alt_m: 200.0}}\n", "min.yaml");
    RS_CHECK_NEAR(r.origin.lat_deg, 45.0, 0);
    RS_CHECK_NEAR(r.origin.alt_m, 200.0, 0);
    RS_CHECK(r.camera.model == RigCameraModel::pinhole);
    RS_CHECK(r.camera.width_px == 2452 && r.camera.height_px == 2056);
    RS_CHECK(r.camera.distortion.size() == 5);
    RS_CHECK_NEAR(r.camera.pixel_noise_px, 0.5, 0);
    RS_CHECK(r.tags.family == "tag36h11");
    RS_CHECK(r.tags.map.empty());
    RS_CHECK_NEAR(r.camera.q_body_from_cam.w(), 1.0, 0);
}

static void rig_example_file_loads()
{
    Rig r = rig_load(RIG_EXAMPLE_PATH);
    RS_CHECK(r.tags.map.size() == 2);
    RS_CHECK(r.tags.find(1) != nullptr);
    RS_CHECK(r.tags.find(7) == nullptr);
    RS_CHECK_NEAR(r.tags.find(1)->size_m, 0.16, 0);  // default_size_m
    RS_CHECK_NEAR(r.camera.p_cam_in_body_m.x(), 0.10, 1e-12);
    // camera z maps to body x
    Eigen::Vector3d z_in_body = r.camera.q_body_from_cam * Eigen::Vector3d::UnitZ();
    RS_CHECK_NEAR(z_in_body.x(), 1.0, 1e-9);
}

static void rig_missing_origin_is_an_error_naming_site()
{
    std::string e = rig_error_of("camera: {fx: 100}\n");
    RS_CHECK_MSG(contains(e, "bad.yaml") && contains(e, "site"), "%s", e.c_str());
    e = rig_error_of("");
    RS_CHECK_MSG(contains(e, "site"), "%s", e.c_str());
    e = rig_error_of("site: {origin: {lat_deg: 45.0, lon_deg: 5.0}}\n");
    RS_CHECK_MSG(contains(e, "site.origin.alt_m") && contains(e, "missing"), "%s", e.c_str());
}

static void rig_platform_is_handheld_or_trolley()
{
    const std::string o = "site: {origin: {lat_deg: 45.0, lon_deg: 5.0, alt_m: 200.0}}\n";
    RS_CHECK(rig_parse(o, "a.yaml").platform == "handheld");
    RS_CHECK(rig_parse(o + "platform: trolley\n", "a.yaml").platform == "trolley");
    const std::string e = rig_error_of(o + "platform: bicycle\n");
    RS_CHECK_MSG(contains(e, "bad.yaml") && contains(e, "platform") && contains(e, "handheld or trolley"), "%s",
                 e.c_str());
}

static void rig_bad_values_name_key_and_file()
{
    const std::string o = "site: {origin: {lat_deg: 45.0, lon_deg: 5.0, alt_m: 200.0}}\n";
    std::string e = rig_error_of(o + "camera: {fx: abc}\n");
    RS_CHECK_MSG(contains(e, "bad.yaml: camera.fx:") && contains(e, "abc"), "%s", e.c_str());
    e = rig_error_of("site: {origin: {lat_deg: 95.0, lon_deg: 5.0, alt_m: 200.0}}\n");
    RS_CHECK_MSG(contains(e, "site.origin.lat_deg") && contains(e, "range"), "%s", e.c_str());
    e = rig_error_of(o + "camera: {model: fisheye}\n");
    RS_CHECK_MSG(contains(e, "camera.model"), "%s", e.c_str());
    e = rig_error_of(o + "camera: {distortion: [1, 2, 3]}\n");
    RS_CHECK_MSG(contains(e, "camera.distortion") && contains(e, "5"), "%s", e.c_str());
    e = rig_error_of(o + "camera: {model: equidistant, distortion: [0.1, 0, 0, 0]}\n");
    RS_CHECK_MSG(e.empty(), "%s", e.c_str());
    e = rig_error_of(o + "camera: {q_body_from_cam: [1, 1, 0, 0]}\n");
    RS_CHECK_MSG(contains(e, "camera.q_body_from_cam") && contains(e, "unit"), "%s", e.c_str());
    e = rig_error_of(o + "camera: {fxx: 3}\n");
    RS_CHECK_MSG(contains(e, "camera.fxx") && contains(e, "unknown"), "%s", e.c_str());
    e = rig_error_of(o + "tags: {map: [{id: 3, p_tag_in_site_m: [0, 0], q_site_from_tag: [1, 0, 0, 0]}]}\n");
    RS_CHECK_MSG(contains(e, "tags.map[0].p_tag_in_site_m"), "%s", e.c_str());
    e = rig_error_of(o + "tags: {map: [{id: 3, p_tag_in_site_m: [0, 0, 0], q_site_from_tag: [1, 0, 0, 0]},"
                         " {id: 3, p_tag_in_site_m: [0, 0, 1], q_site_from_tag: [1, 0, 0, 0]}]}\n");
    RS_CHECK_MSG(contains(e, "tags.map[1].id") && contains(e, "twice"), "%s", e.c_str());
    e = rig_error_of(o + "camera: [1, 2\n");
    RS_CHECK_MSG(contains(e, "bad.yaml") && contains(e, "line"), "%s", e.c_str());
    e = rig_error_of(o + "camera: {width: 12.5}\n");
    RS_CHECK_MSG(contains(e, "camera.width"), "%s", e.c_str());
}

static void rig_unreadable_file_is_an_error_naming_it()
{
    std::string e;
    try {
        rig_load("/nonexistent/rig.yaml");
    } catch (const RigError &x) {
        e = x.what();
    }
    RS_CHECK_MSG(contains(e, "/nonexistent/rig.yaml"), "%s", e.c_str());
}

// issue 14: a misspelled section was silently ignored, a directory was "the rig file is empty"
static void rig_misspelled_section_and_directory_are_errors_naming_them()
{
    std::string e;
    try {
        rig_parse("site: {origin: {lat_deg: 45.0, lon_deg: 5.0, alt_m: 200.0}}\ncamra:\n  fx: 100.0\n", "typo.yaml");
    } catch (const RigError &x) {
        e = x.what();
    }
    RS_CHECK_MSG(contains(e, "typo.yaml") && contains(e, "camra") && contains(e, "line 2"), "%s", e.c_str());
    e.clear();
    try {
        rig_load("/tmp");
    } catch (const RigError &x) {
        e = x.what();
    }
    RS_CHECK_MSG(contains(e, "/tmp") && contains(e, "is a directory") && !contains(e, "empty"), "%s", e.c_str());
}

// issue 21: the INS's mounting is part of the rig file (the simulator drives the INS through it)
static void rig_ins_mounting_is_read_and_checked()
{
    const std::string o = "site: {origin: {lat_deg: 45.0, lon_deg: 5.0, alt_m: 200.0}}\n";
    Rig r = rig_parse(o + "ins: {q_body_from_ins: [0.7071067811865476, 0, 0, 0.7071067811865476],"
                          " p_ins_in_body_m: [-0.2, 0, 0.05]}\n",
                      "ins.yaml");
    RS_CHECK(std::abs(r.ins.p_ins_in_body_m.x() + 0.2) < 1e-12 && std::abs(r.ins.p_ins_in_body_m.z() - 0.05) < 1e-12);
    RS_CHECK(std::abs(r.ins.q_body_from_ins.z() - 0.7071067811865476) < 1e-9);
    RS_CHECK(rig_parse(o, "none.yaml").ins.p_ins_in_body_m.isZero());
    std::string e = rig_error_of(o + "ins: {p_ins_in_body: [0, 0, 0]}\n");
    RS_CHECK_MSG(contains(e, "ins.p_ins_in_body") && contains(e, "unknown"), "%s", e.c_str());
    e = rig_error_of(o + "ins: {q_body_from_ins: [2, 0, 0, 0]}\n");
    RS_CHECK_MSG(contains(e, "ins.q_body_from_ins") && contains(e, "unit"), "%s", e.c_str());
}

static void rig_parser_never_crashes_on_junk()
{
    rs_rng_seed(7);
    const char alphabet[] = "{}[]:,- \n\t#'\"abc019.&*!|>%@`";
    for (int k = 0; k < 3000; k++) {
        std::string s = "site: {origin: {lat_deg: 1, lon_deg: 2, alt_m: 3}}\n";
        int n = (int)(rs_rng_uniform() * 60);
        for (int i = 0; i < n; i++)
            s += alphabet[(int)(rs_rng_uniform() * (sizeof alphabet - 1))];
        try {
            rig_parse(s, "junk.yaml");
        } catch (const RigError &) {
        }
    }
    RS_CHECK(1);
}

int main()
{
    RS_RUN(rig_with_only_origin_takes_documented_defaults);
    RS_RUN(rig_example_file_loads);
    RS_RUN(rig_missing_origin_is_an_error_naming_site);
    RS_RUN(rig_bad_values_name_key_and_file);
    RS_RUN(rig_platform_is_handheld_or_trolley);
    RS_RUN(rig_unreadable_file_is_an_error_naming_it);
    RS_RUN(rig_misspelled_section_and_directory_are_errors_naming_them);
    RS_RUN(rig_ins_mounting_is_read_and_checked);
    RS_RUN(rig_parser_never_crashes_on_junk);
    RS_DONE();
}
