/* sb_crc: CRC-32 (IEEE, reflected) bit by bit, for the sync board's telegrams and commands. */
#include "sb_crc.h"

uint32_t sb_crc32_update(uint32_t crc, const uint8_t *data, size_t len)
{
    for (size_t i = 0; i < len; i++) {
        crc ^= data[i];
        for (int b = 0; b < 8; b++)
            crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return crc;
}

uint32_t sb_crc32(const uint8_t *data, size_t len)
{
    return sb_crc32_update(SB_CRC32_INIT, data, len) ^ 0xFFFFFFFFu;
}
