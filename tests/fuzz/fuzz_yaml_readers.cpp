// libFuzzer target: the rig and tuning YAML readers (rig_parse, config_parse) on any text: a value is parsed or
// a RigError names what is wrong; nothing else may escape (yaml-cpp's own exceptions included).
#include <cstddef>
#include <cstdint>
#include <string>

#include "ekf_config.hpp"
#include "rig.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    const std::string text((const char *)data + 1, size - 1);
    try {
        if (data[0] & 1)
            (void)rigsync::config_parse(text, "fuzz.yaml");
        else
            (void)rigsync::rig_parse(text, "fuzz.yaml");
    } catch (const rigsync::RigError &e) {
        if (std::string(e.what()).rfind("fuzz.yaml", 0) != 0)
            __builtin_trap();  // every error names the file
    }
    return 0;
}
