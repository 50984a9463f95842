/* sb_crc: CRC-32 (IEEE 802.3, reflected, as zlib) over the sync board's frames; plain C, no tables. */
#ifndef SB_CRC_H
#define SB_CRC_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/*
 * CRC-32/ISO-HDLC: polynomial 0x04C11DB7 (reflected 0xEDB88320), initial value and final xor 0xFFFFFFFF, check
 * value 0xCBF43926 for "123456789". It detects every error burst of up to 32 bits and every error of up to
 * three bits in a frame of this protocol's size. Bitwise (no table): 8 shifts a byte, about 100 cycles on a
 * Cortex-M4, a few hundred bytes a second here.
 */
uint32_t sb_crc32(const uint8_t *data, size_t len);
/* continues a CRC: sb_crc32(a+b) == sb_crc32_update(sb_crc32_update(SB_CRC32_INIT, a), b) ^ 0xFFFFFFFF */
#define SB_CRC32_INIT 0xFFFFFFFFu
uint32_t sb_crc32_update(uint32_t crc, const uint8_t *data, size_t len);

#ifdef __cplusplus
}
#endif
#endif
