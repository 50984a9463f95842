// Rig file parser: site origin (required), camera model and extrinsics, tag map; defaults documented in README.
#include "rig.hpp"

#include <set>

#include "yaml_read.hpp"

namespace rigsync {

const RigTag *RigTags::find(int id) const
{
    for (const auto &t : map)
        if (t.id == id)
            return &t;
    return nullptr;
}

static void rig_parse_camera(const YAML::Node &n, const YamlAt &at, RigCamera &c)
{
    yaml_check_keys(n, at,
                    {"model", "width", "height", "fx", "fy", "cx", "cy", "distortion", "pixel_noise_px",
                     "q_body_from_cam", "p_cam_in_body_m"});
    std::string model = "pinhole";
    yaml_opt(n, "model", at, model);
    if (model == "pinhole")
        c.model = RigCameraModel::pinhole;
    else if (model == "equidistant")
        c.model = RigCameraModel::equidistant;
    else
        at.child("model").fail("expected pinhole or equidistant, got '" + model + "'");
    yaml_opt(n, "width", at, c.width_px, 1, 65535);
    yaml_opt(n, "height", at, c.height_px, 1, 65535);
    yaml_opt(n, "fx", at, c.fx_px, 1e-6, 1e7);
    yaml_opt(n, "fy", at, c.fy_px, 1e-6, 1e7);
    yaml_opt(n, "cx", at, c.cx_px, -1e6, 1e6);
    yaml_opt(n, "cy", at, c.cy_px, -1e6, 1e6);
    const size_t ncoef = c.model == RigCameraModel::pinhole ? 5 : 4;
    if (n["distortion"].IsDefined() && !n["distortion"].IsNull())
        c.distortion = yaml_doubles(n["distortion"], at.child("distortion"), ncoef, ncoef);
    else
        c.distortion.assign(ncoef, 0.0);
    yaml_opt(n, "pixel_noise_px", at, c.pixel_noise_px, 1e-6, 1e3);
    if (n["q_body_from_cam"].IsDefined() && !n["q_body_from_cam"].IsNull())
        c.q_body_from_cam = yaml_quat_wxyz(n["q_body_from_cam"], at.child("q_body_from_cam"));
    if (n["p_cam_in_body_m"].IsDefined() && !n["p_cam_in_body_m"].IsNull())
        c.p_cam_in_body_m = yaml_vec3(n["p_cam_in_body_m"], at.child("p_cam_in_body_m"));
}

static void rig_parse_tags(const YAML::Node &n, const YamlAt &at, RigTags &t)
{
    yaml_check_keys(n, at, {"family", "default_size_m", "map"});
    yaml_opt(n, "family", at, t.family);
    if (t.family.empty())
        at.child("family").fail("must not be empty");
    yaml_opt(n, "default_size_m", at, t.default_size_m, 1e-4, 100.0);
    const YAML::Node m = n["map"];
    if (!m.IsDefined() || m.IsNull())
        return;
    const YamlAt mat = at.child("map");
    if (!m.IsSequence())
        mat.fail("expected a list of tags");
    std::set<int> seen;
    for (size_t i = 0; i < m.size(); i++) {
        const YamlAt e = mat.index(i);
        const YAML::Node tn = m[i];
        yaml_check_keys(tn, e, {"id", "size_m", "p_tag_in_site_m", "q_site_from_tag"});
        RigTag tag;
        tag.size_m = t.default_size_m;
        tag.id = yaml_int_in(tn["id"], e.child("id"), 0, 1 << 20);
        if (!seen.insert(tag.id).second)
            e.child("id").fail("tag id " + std::to_string(tag.id) + " appears twice in the map");
        yaml_opt(tn, "size_m", e, tag.size_m, 1e-4, 100.0);
        tag.p_tag_in_site_m = yaml_vec3(tn["p_tag_in_site_m"], e.child("p_tag_in_site_m"));
        tag.q_site_from_tag = yaml_quat_wxyz(tn["q_site_from_tag"], e.child("q_site_from_tag"));
        t.map.push_back(tag);
    }
}

static Rig rig_parse_checked(const std::string &yaml_text, const std::string &name)
{
    Rig rig;
    rig.path = name;
    const YamlAt top{name, ""};
    const YAML::Node root = yaml_load_text(yaml_text, name);
    if (!root.IsDefined() || root.IsNull())
        top.child("site").fail("missing (the rig file is empty; site.origin is required)");
    if (!root.IsMap())
        top.fail("expected a mapping with site, camera, tags");
    // a misspelled section would be silently ignored: every top-level key must be one of these
    yaml_check_keys(root, top, {"site", "camera", "tags", "ins", "platform"});
    if (root["platform"]) {
        const YamlAt pat = top.child("platform");
        const YAML::Node pn = root["platform"];
        if (!pn.IsScalar() || (pn.Scalar() != "handheld" && pn.Scalar() != "trolley"))
            pat.fail("expected handheld or trolley");
        rig.platform = pn.Scalar();
    }
    const YAML::Node site = root["site"];
    const YamlAt sat = top.child("site");
    if (!yaml_is_map_or_absent(site, sat))
        sat.fail("missing (site.origin is required)");
    yaml_check_keys(site, sat, {"origin"});
    const YAML::Node o = site["origin"];
    const YamlAt oat = sat.child("origin");
    if (!yaml_is_map_or_absent(o, oat))
        oat.fail("missing (lat_deg, lon_deg, alt_m are required)");
    yaml_check_keys(o, oat, {"lat_deg", "lon_deg", "alt_m"});
    rig.origin.lat_deg = yaml_double_in(o["lat_deg"], oat.child("lat_deg"), -90.0, 90.0);
    rig.origin.lon_deg = yaml_double_in(o["lon_deg"], oat.child("lon_deg"), -180.0, 360.0);
    rig.origin.alt_m = yaml_double_in(o["alt_m"], oat.child("alt_m"), -1000.0, 10000.0);

    const YAML::Node cam = root["camera"];
    if (yaml_is_map_or_absent(cam, top.child("camera")))
        rig_parse_camera(cam, top.child("camera"), rig.camera);
    const YAML::Node tags = root["tags"];
    if (yaml_is_map_or_absent(tags, top.child("tags")))
        rig_parse_tags(tags, top.child("tags"), rig.tags);
    const YAML::Node ins = root["ins"];
    const YamlAt iat = top.child("ins");
    if (yaml_is_map_or_absent(ins, iat)) {
        yaml_check_keys(ins, iat, {"q_body_from_ins", "p_ins_in_body_m"});
        if (ins["q_body_from_ins"].IsDefined() && !ins["q_body_from_ins"].IsNull())
            rig.ins.q_body_from_ins = yaml_quat_wxyz(ins["q_body_from_ins"], iat.child("q_body_from_ins"));
        if (ins["p_ins_in_body_m"].IsDefined() && !ins["p_ins_in_body_m"].IsNull())
            rig.ins.p_ins_in_body_m = yaml_vec3(ins["p_ins_in_body_m"], iat.child("p_ins_in_body_m"));
    }
    return rig;
}

Rig rig_load(const std::string &path)
{
    return rig_parse(yaml_read_file(path), path);
}

Rig rig_parse(const std::string &yaml_text, const std::string &name)
{
    try {
        return rig_parse_checked(yaml_text, name);
    } catch (const YAML::Exception &e) {
        // a node shape this parser did not expect: still an error naming the file
        throw RigError(name + ": unexpected YAML structure at line " + std::to_string(e.mark.line + 1) + ": " + e.msg);
    }
}

}  // namespace rigsync
