/*
 * The loop's messages as raw CDR, the way pneumatic_suspension_ros/wire.py reads and
 * writes them: only the fields the law uses are read, and valve_voltage is a template
 * patched per answer. Why raw: no message struct is filled or freed per sample.
 */
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "ecu_node.h"

#define HDR 4u           /* encapsulation bytes before the CDR body */
#define IMU_DOUBLES 37u  /* sensor_msgs/Imu after its header, in float64s */
#define IMU_Z ((4u + 9u + 3u + 9u + 2u) * 8u)

static uint32_t u32_at(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static double f64_at(const uint8_t *p) {
    double v;
    memcpy(&v, p, sizeof v);  /* little endian hosts only: checked at build (ecu_build.py) */
    return v;
}

static size_t align(size_t at, size_t n) {
    return at + ((n - ((at - HDR) % n)) % n);
}

static int fail(ecu_wire_error *err, const char *what, const char *fmt, ...) {
    if (err != NULL) {
        char line[120];
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(line, sizeof line, fmt, ap);
        va_end(ap);
        snprintf(err->text, sizeof err->text, "%s: %s", what, line);
    }
    return -1;
}

/* (sec, nanosec, offset after frame_id) of a message that starts with std_msgs/Header */
static int after_header(const uint8_t *d, size_t size, const char *what, int32_t *sec,
                        uint32_t *nanosec, size_t *end, ecu_wire_error *err) {
    size_t n;
    if (size < HDR + 12u) {
        return fail(err, what, "%zu bytes is too short for a header", size);
    }
    if (d[0] != 0 || d[1] != 1) {
        return fail(err, what, "encapsulation %02x %02x is not plain CDR little endian (00 01 ..)",
                    (unsigned)d[0], (unsigned)d[1]);
    }
    *sec = (int32_t)u32_at(d + HDR);
    *nanosec = u32_at(d + HDR + 4u);
    n = u32_at(d + HDR + 8u);
    if (n < 1u) {
        return fail(err, what, "frame_id length 0 (a CDR string counts its NUL)");
    }
    if (n > size - (HDR + 12u)) {
        return fail(err, what, "frame_id length %zu does not fit in %zu bytes", n, size);
    }
    *end = HDR + 12u + n;
    if (d[*end - 1u] != 0) {
        return fail(err, what, "frame_id of length %zu does not end in NUL", n);
    }
    return 0;
}

int ecu_decode_imu(const uint8_t *data, size_t size, int32_t *sec, uint32_t *nanosec,
                   double *accel_z, ecu_wire_error *err) {
    const char *what = "sensor_msgs/Imu";
    size_t end, first;
    if (after_header(data, size, what, sec, nanosec, &end, err) != 0) {
        return -1;
    }
    first = align(end, 8u);
    if (first + IMU_DOUBLES * 8u > size) {
        return fail(err, what, "%zu bytes, but the body needs %zu", size, first + IMU_DOUBLES * 8u);
    }
    *accel_z = f64_at(data + first + IMU_Z);
    return 0;
}

int ecu_decode_joint_state_heads(const uint8_t *data, size_t size, int32_t *sec,
                                 uint32_t *nanosec, double heads[3], int has[3],
                                 ecu_wire_error *err) {
    static const char *const fields[3] = {"position", "velocity", "effort"};
    const char *what = "sensor_msgs/JointState";
    size_t at, names, i;
    int f;
    if (after_header(data, size, what, sec, nanosec, &at, err) != 0) {
        return -1;
    }
    at = align(at, 4u);
    if (at + 4u > size) {
        return fail(err, what, "%zu bytes, but the name count needs %zu", size, at + 4u);
    }
    names = u32_at(data + at);
    at += 4u;
    for (i = 0; i < names; i++) {
        size_t n;
        at = align(at, 4u);
        if (at + 4u > size) {
            return fail(err, what, "%zu bytes, but the length of name[%zu] needs more", size, i);
        }
        n = u32_at(data + at);
        at += 4u;
        if (n < 1u || n > size - at || data[at + n - 1u] != 0) {
            return fail(err, what, "name[%zu] of length %zu is not a NUL-terminated string", i, n);
        }
        at += n;
    }
    for (f = 0; f < 3; f++) {
        size_t count;
        at = align(at, 4u);
        if (at + 4u > size) {
            return fail(err, what, "%zu bytes, but the %s count needs %zu", size, fields[f],
                        at + 4u);
        }
        count = u32_at(data + at);
        at += 4u;
        has[f] = count > 0u;
        heads[f] = 0.0;
        if (count > 0u) {
            at = align(at, 8u);
            if (count > (size - at) / 8u) {
                return fail(err, what, "%zu bytes, but %zu values need more", size, count);
            }
            heads[f] = f64_at(data + at);
            at += 8u * count;
        }
    }
    return 0;
}

/* -- valve_voltage ------------------------------------------------------------------ */

static void put_u32(ecu_valve_encoder *e, uint32_t v) {
    while ((e->size - HDR) % 4u) {
        e->buf[e->size++] = 0;
    }
    e->buf[e->size++] = (uint8_t)(v & 0xffu);
    e->buf[e->size++] = (uint8_t)((v >> 8) & 0xffu);
    e->buf[e->size++] = (uint8_t)((v >> 16) & 0xffu);
    e->buf[e->size++] = (uint8_t)((v >> 24) & 0xffu);
}

void ecu_valve_encoder_init(ecu_valve_encoder *e) {
    static const char name[] = "servo_valve";
    memset(e, 0, sizeof *e);
    e->buf[1] = 1;  /* 00 01 00 00: plain CDR, little endian */
    e->size = HDR;
    e->stamp_at = e->size;
    put_u32(e, 0);  /* stamp.sec */
    put_u32(e, 0);  /* stamp.nanosec */
    put_u32(e, 1);  /* frame_id "": its NUL */
    e->buf[e->size++] = 0;
    put_u32(e, 1);  /* name: one */
    put_u32(e, (uint32_t)sizeof name);
    memcpy(e->buf + e->size, name, sizeof name);
    e->size += sizeof name;
    put_u32(e, 0);  /* position */
    put_u32(e, 0);  /* velocity */
    put_u32(e, 1);  /* effort: one */
    while ((e->size - HDR) % 8u) {
        e->buf[e->size++] = 0;
    }
    e->value_at = e->size;
    e->size += 8u;
}

void ecu_valve_encode(ecu_valve_encoder *e, int64_t stamp_ns, double u) {
    int64_t sec = stamp_ns / 1000000000LL, nsec = stamp_ns % 1000000000LL;
    uint32_t s, n;
    if (nsec < 0) {  /* floor division, as Python's divmod */
        nsec += 1000000000LL;
        sec -= 1;
    }
    s = (uint32_t)(int32_t)sec;
    n = (uint32_t)nsec;
    e->buf[e->stamp_at + 0] = (uint8_t)(s & 0xffu);
    e->buf[e->stamp_at + 1] = (uint8_t)((s >> 8) & 0xffu);
    e->buf[e->stamp_at + 2] = (uint8_t)((s >> 16) & 0xffu);
    e->buf[e->stamp_at + 3] = (uint8_t)((s >> 24) & 0xffu);
    e->buf[e->stamp_at + 4] = (uint8_t)(n & 0xffu);
    e->buf[e->stamp_at + 5] = (uint8_t)((n >> 8) & 0xffu);
    e->buf[e->stamp_at + 6] = (uint8_t)((n >> 16) & 0xffu);
    e->buf[e->stamp_at + 7] = (uint8_t)((n >> 24) & 0xffu);
    memcpy(e->buf + e->value_at, &u, sizeof u);
}
