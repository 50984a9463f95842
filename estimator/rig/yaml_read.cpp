// Checked YAML readers: conversions with range checks, and errors that name the file, line and key.
#include "yaml_read.hpp"

#include <sys/stat.h>

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>

namespace rigsync {

void YamlAt::fail(const std::string &what) const
{
    throw RigError(file + ": " + (key.empty() ? std::string("(top level)") : key) + ": " + what);
}

static std::string yaml_where(const YAML::Node &n)
{
    const YAML::Mark m = n.Mark();
    if (m.line < 0)
        return "";
    return " (line " + std::to_string(m.line + 1) + ")";
}

YAML::Node yaml_load_text(const std::string &text, const std::string &file)
{
    try {
        return YAML::Load(text);
    } catch (const YAML::Exception &e) {
        throw RigError(file + ": YAML syntax error at line " + std::to_string(e.mark.line + 1) + ", column " +
                       std::to_string(e.mark.column + 1) + ": " + e.msg);
    }
}

std::string yaml_read_file(const std::string &path)
{
    struct stat st;
    if (::stat(path.c_str(), &st) != 0)
        throw RigError(path + ": cannot open the file: " + std::strerror(errno));
    if (S_ISDIR(st.st_mode))
        throw RigError(path + ": is a directory, not a YAML file");
    std::ifstream f(path, std::ios::binary);
    if (!f)
        throw RigError(path + ": cannot open the file: " + std::strerror(errno));
    std::ostringstream ss;
    ss << f.rdbuf();
    if (f.bad())
        throw RigError(path + ": cannot read the file: " + std::strerror(errno));
    return ss.str();
}

bool yaml_is_map_or_absent(const YAML::Node &n, const YamlAt &at)
{
    if (!n.IsDefined() || n.IsNull())
        return false;
    if (!n.IsMap())
        at.fail("expected a mapping" + yaml_where(n));
    return true;
}

void yaml_check_keys(const YAML::Node &n, const YamlAt &at, std::initializer_list<const char *> allowed)
{
    if (!n.IsMap())
        at.fail("expected a mapping" + yaml_where(n));
    for (const auto &kv : n) {
        if (!kv.first.IsScalar())
            at.fail("a key is not a plain name" + yaml_where(kv.first));
        const std::string k = kv.first.Scalar();
        bool ok = false;
        for (const char *a : allowed)
            ok = ok || k == a;
        if (!ok) {
            std::string list;
            for (const char *a : allowed)
                list += std::string(list.empty() ? "" : ", ") + a;
            at.child(k).fail("unknown key" + yaml_where(kv.first) + " (known here: " + list + ")");
        }
    }
}

double yaml_double(const YAML::Node &n, const YamlAt &at)
{
    if (!n.IsDefined() || n.IsNull())
        at.fail("missing value");
    if (!n.IsScalar())
        at.fail("expected a number" + yaml_where(n));
    const std::string s = n.Scalar();
    char *end = nullptr;
    errno = 0;
    const double v = std::strtod(s.c_str(), &end);
    if (s.empty() || end == s.c_str() || *end != '\0' || !std::isfinite(v))
        at.fail("expected a finite number, got '" + s + "'" + yaml_where(n));
    return v;
}

double yaml_double_in(const YAML::Node &n, const YamlAt &at, double lo, double hi)
{
    const double v = yaml_double(n, at);
    if (v < lo || v > hi) {
        std::ostringstream ss;
        ss.precision(10);
        ss << v << " is out of range [" << lo << ", " << hi << "]" << yaml_where(n);
        at.fail(ss.str());
    }
    return v;
}

int yaml_int_in(const YAML::Node &n, const YamlAt &at, long lo, long hi)
{
    if (!n.IsDefined() || n.IsNull())
        at.fail("missing value");
    if (!n.IsScalar())
        at.fail("expected an integer" + yaml_where(n));
    const std::string s = n.Scalar();
    char *end = nullptr;
    errno = 0;
    const long v = std::strtol(s.c_str(), &end, 10);
    if (s.empty() || end == s.c_str() || *end != '\0' || errno == ERANGE)
        at.fail("expected an integer, got '" + s + "'" + yaml_where(n));
    if (v < lo || v > hi)
        at.fail(std::to_string(v) + " is out of range [" + std::to_string(lo) + ", " + std::to_string(hi) + "]" +
                yaml_where(n));
    return (int)v;
}

bool yaml_bool(const YAML::Node &n, const YamlAt &at)
{
    if (!n.IsDefined() || n.IsNull() || !n.IsScalar())
        at.fail("expected true or false" + yaml_where(n));
    const std::string s = n.Scalar();
    if (s == "true" || s == "True" || s == "yes" || s == "on" || s == "1")
        return true;
    if (s == "false" || s == "False" || s == "no" || s == "off" || s == "0")
        return false;
    at.fail("expected true or false, got '" + s + "'" + yaml_where(n));
}

std::string yaml_string(const YAML::Node &n, const YamlAt &at)
{
    if (!n.IsDefined() || n.IsNull() || !n.IsScalar())
        at.fail("expected a string" + yaml_where(n));
    return n.Scalar();
}

std::vector<double> yaml_doubles(const YAML::Node &n, const YamlAt &at, size_t min_len, size_t max_len)
{
    if (!n.IsDefined() || n.IsNull())
        at.fail("missing value");
    if (!n.IsSequence())
        at.fail("expected a list of numbers" + yaml_where(n));
    if (n.size() < min_len || n.size() > max_len) {
        std::string want = min_len == max_len ? std::to_string(min_len)
                                              : std::to_string(min_len) + " to " + std::to_string(max_len);
        at.fail("expected " + want + " numbers, got " + std::to_string(n.size()) + yaml_where(n));
    }
    std::vector<double> v;
    for (size_t i = 0; i < n.size(); i++)
        v.push_back(yaml_double(n[i], at.index(i)));
    return v;
}

Eigen::Vector3d yaml_vec3(const YAML::Node &n, const YamlAt &at)
{
    const auto v = yaml_doubles(n, at, 3, 3);
    return Eigen::Vector3d(v[0], v[1], v[2]);
}

Eigen::Quaterniond yaml_quat_wxyz(const YAML::Node &n, const YamlAt &at)
{
    const auto v = yaml_doubles(n, at, 4, 4);
    const double norm = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3]);
    if (std::fabs(norm - 1.0) > 1e-3) {
        std::ostringstream ss;
        ss << "quaternion [w, x, y, z] must have unit norm, got norm " << norm << yaml_where(n);
        at.fail(ss.str());
    }
    Eigen::Quaterniond q(v[0], v[1], v[2], v[3]);
    q.normalize();
    return q;
}

// the child node, or an undefined node when parent is not a map or lacks the key (copying never throws)
static YAML::Node yaml_child(const YAML::Node &parent, const char *key)
{
    if (!parent.IsDefined() || !parent.IsMap())
        return YAML::Node(YAML::NodeType::Undefined);
    return parent[key];
}

static bool yaml_given(const YAML::Node &n) { return n.IsDefined() && !n.IsNull(); }

void yaml_opt(const YAML::Node &parent, const char *key, const YamlAt &at, double &out, double lo, double hi)
{
    const YAML::Node n = yaml_child(parent, key);
    if (yaml_given(n))
        out = yaml_double_in(n, at.child(key), lo, hi);
}

void yaml_opt(const YAML::Node &parent, const char *key, const YamlAt &at, int &out, long lo, long hi)
{
    const YAML::Node n = yaml_child(parent, key);
    if (yaml_given(n))
        out = yaml_int_in(n, at.child(key), lo, hi);
}

void yaml_opt(const YAML::Node &parent, const char *key, const YamlAt &at, bool &out)
{
    const YAML::Node n = yaml_child(parent, key);
    if (yaml_given(n))
        out = yaml_bool(n, at.child(key));
}

void yaml_opt(const YAML::Node &parent, const char *key, const YamlAt &at, std::string &out)
{
    const YAML::Node n = yaml_child(parent, key);
    if (yaml_given(n))
        out = yaml_string(n, at.child(key));
}

}  // namespace rigsync
