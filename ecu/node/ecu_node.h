/*
 * ecu_controller's parts below the ROS plumbing: the wire (raw CDR of the three
 * message types the loop uses), the actuator_state pairing and the parameters.
 * Plain C99 with no rcl inside, so the node's main file is the only one that
 * talks to the middleware (docs/ECU.md, "The native node").
 */
#ifndef ECU_NODE_H
#define ECU_NODE_H

#include <stddef.h>
#include <stdint.h>

#include "psr_ecu.h"

/* -- wire (pneumatic_suspension_ros/wire.py, wire_state.py) ------------------------ */

/** A decode failure: the message says which field did not fit (one line). */
typedef struct {
    char text[160];
} ecu_wire_error;

/** header.stamp and linear_acceleration.z of a sensor_msgs/Imu (plain CDR, little endian). */
int ecu_decode_imu(const uint8_t *data, size_t size, int32_t *sec, uint32_t *nanosec,
                   double *accel_z, ecu_wire_error *err);

/** header.stamp and position[0], velocity[0], effort[0] of a sensor_msgs/JointState;
    *has_* is 0 where that array is empty. */
int ecu_decode_joint_state_heads(const uint8_t *data, size_t size, int32_t *sec,
                                 uint32_t *nanosec, double heads[3], int has[3],
                                 ecu_wire_error *err);

/** valve_voltage as pi_controller sends it: JointState(name ["servo_valve"], effort [u]),
    frame_id "", pre-serialized once and patched per answer (wire.JointStateEncoder). */
typedef struct {
    uint8_t buf[96];
    size_t size;
    size_t stamp_at;
    size_t value_at;
} ecu_valve_encoder;

void ecu_valve_encoder_init(ecu_valve_encoder *enc);
void ecu_valve_encode(ecu_valve_encoder *enc, int64_t stamp_ns, double u);

/* -- pairing (loop/pairing.py ActuatorPairing) -------------------------------------- */

#define ECU_PAIR_BUFFER 1000
#define ECU_PAIR_AGE_BINS 4

typedef struct {
    int64_t t;
    double v[3];   /* sprung_accel: v[0] = accel, sec/nanosec from t; actuator: travel, rate, force */
} ecu_pair_item;

/** Items sorted by stamp, oldest first, in a ring that never holds more than BUFFER + 1. */
typedef struct {
    ecu_pair_item items[ECU_PAIR_BUFFER + 2];
    size_t head, count;
} ecu_pair_queue;

typedef struct {
    int exact;
    int64_t dt_ns, max_age_ns;
    ecu_pair_queue accel;     /* exact: samples waiting for a reading */
    ecu_pair_queue readings;  /* exact: readings waiting; newest: the recent readings */
    uint64_t unpaired_accel, unpaired_actuator;
    uint64_t age_counts[ECU_PAIR_AGE_BINS];
} ecu_pairing;

/** One completed pair: the sprung_accel sample and its reading (NULL-like: has_reading 0). */
typedef struct {
    int64_t t;
    double accel;
    int has_reading;
    double reading[3];
} ecu_pair;

void ecu_pairing_init(ecu_pairing *p, int exact, int64_t dt_ns, int64_t max_age_ticks);
/** actuator_state stamped t; fills out (at most cap) with the pairs now complete. */
size_t ecu_pairing_reading(ecu_pairing *p, int64_t t, const double reading[3], ecu_pair *out,
                           size_t cap);
/** sprung_accel stamped t; the pairs to answer now (newest: always exactly one). */
size_t ecu_pairing_sample(ecu_pairing *p, int64_t t, double accel, ecu_pair *out, size_t cap);

/* -- parameters (model/params.py, nodes/params.py, nodes/pi_controller.py) ---------- */

typedef struct {
    /* the run settings (the params file's wildcard node section) */
    char configuration[16];
    double duration, dt, substeps;
    char mode[16];
    double actuation_delay_ticks;
    /* the node's own */
    int64_t sched_priority;
    int64_t sched_slice_us;
    char cpu_affinity[8], cpu_wake_latency[8];
    int64_t timer_slack_ns;  /* the loop thread's (prctl PR_SET_TIMERSLACK) */
    int64_t stale_ticks;
    double max_abs_accel, failsafe_period;
    int64_t wait_valve_subscribers;
    char actuator_pairing[8];
    int64_t actuator_max_age_ticks;
    double start_timeout, idle_timeout;
    int autostart;  /* configure and activate at start (lifecycle.h) */
    /* controller.* */
    psr_ecu_gains gains;
} ecu_settings;

/** One parameter as the YAML/-p parser gave it (rcl_variant_t without rcl). */
typedef enum { ECU_V_NONE, ECU_V_BOOL, ECU_V_INT, ECU_V_DOUBLE, ECU_V_STRING, ECU_V_ARRAY } ecu_vkind;

typedef struct {
    const char *name;
    ecu_vkind kind;
    int b;
    int64_t i;
    double d;
    const char *s;   /* string; for an array its Python-like text */
} ecu_value;

void ecu_settings_default(ecu_settings *s);
/** Apply every value (in order; a later one wins) and validate as pi_controller does.
    0 on success, else -1 with a one-line message naming the parameter and the value.
    node_name: for "<node>.<name>: unknown parameter". */
int ecu_settings_apply(ecu_settings *s, const ecu_value *values, size_t n,
                       const char *node_name, char *msg, size_t msg_size);
/** The one-line message of a psr_ecu refusal of g (pi_controller's wording). */
int ecu_gains_message(const psr_ecu_error *err, const psr_ecu_gains *g, char *msg, size_t size);
/** Set controller.<field> (a gain, not the law) in g; -1 if no such gain. */
int ecu_gains_set_field(psr_ecu_gains *g, const char *field, double x);
/** The value of a parameter in force (strings point into s or are constants); -1 if none. */
int ecu_settings_get(const ecu_settings *s, const char *name, ecu_value *out);
/** A value as Python's repr writes it (1.0, 1e-06, 'abc', True), for messages. */
void ecu_repr(const ecu_value *v, char *out, size_t size);
void ecu_repr_double(double x, char *out, size_t size);

#endif /* ECU_NODE_H */
