// Checked YAML readers shared by the rig and tuning parsers: every bad value names the file and the key.
#pragma once

#include <yaml-cpp/yaml.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <initializer_list>
#include <string>
#include <vector>

#include "rig.hpp"

namespace rigsync {

// A position in a YAML file: the file name and the dotted key path (e.g. camera.fx).
struct YamlAt {
    std::string file;
    std::string key;
    YamlAt child(const std::string &k) const { return {file, key.empty() ? k : key + "." + k}; }
    YamlAt index(size_t i) const { return {file, key + "[" + std::to_string(i) + "]"}; }
    [[noreturn]] void fail(const std::string &what) const;
};

// Parses text into a node; a syntax error becomes RigError with the line and column.
YAML::Node yaml_load_text(const std::string &text, const std::string &file);
// Reads a whole file; an unreadable file becomes RigError.
std::string yaml_read_file(const std::string &path);

// Rejects keys of a mapping that are not in `allowed` (catches typos); a non-map node is an error.
void yaml_check_keys(const YAML::Node &n, const YamlAt &at, std::initializer_list<const char *> allowed);
bool yaml_is_map_or_absent(const YAML::Node &n, const YamlAt &at);

double yaml_double(const YAML::Node &n, const YamlAt &at);
double yaml_double_in(const YAML::Node &n, const YamlAt &at, double lo, double hi);  // inclusive range
int yaml_int_in(const YAML::Node &n, const YamlAt &at, long lo, long hi);
bool yaml_bool(const YAML::Node &n, const YamlAt &at);
std::string yaml_string(const YAML::Node &n, const YamlAt &at);
std::vector<double> yaml_doubles(const YAML::Node &n, const YamlAt &at, size_t min_len, size_t max_len);
Eigen::Vector3d yaml_vec3(const YAML::Node &n, const YamlAt &at);
// [w, x, y, z]; must have a norm within 1e-3 of 1 (then normalised).
Eigen::Quaterniond yaml_quat_wxyz(const YAML::Node &n, const YamlAt &at);

// Optional forms: leave `out` untouched when the key is absent (or null).
void yaml_opt(const YAML::Node &parent, const char *key, const YamlAt &at, double &out, double lo, double hi);
void yaml_opt(const YAML::Node &parent, const char *key, const YamlAt &at, int &out, long lo, long hi);
void yaml_opt(const YAML::Node &parent, const char *key, const YamlAt &at, bool &out);
void yaml_opt(const YAML::Node &parent, const char *key, const YamlAt &at, std::string &out);

}  // namespace rigsync
