/* rs_lcm_guard: decoding the messages the C services subscribe to, safe on any bytes. LCM's C decoder mallocs a
 * string's declared length (up to 2 GB) before it checks the bytes are there, leaks it when they are not, and
 * keeps a string without its terminating NUL: a message is checked against its layout before it is decoded.
 * (trigger_t, rigsync-camera's TRIGGER, has no variable field: its generated decoder allocates nothing.) */
#ifndef RS_LCM_GUARD_H
#define RS_LCM_GUARD_H

#include "rigsync_pps_t.h"

#ifdef __cplusplus
extern "C" {
#endif

/* 0 with *out decoded (free it with rigsync_pps_t_decode_cleanup), -1 for a malformed message (nothing held) */
int rs_pps_decode_guarded(const void *buf, int len, rigsync_pps_t *out);

#ifdef __cplusplus
}
#endif
#endif
