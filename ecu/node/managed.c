/*
 * What a managed controller may tell the valve in each lifecycle state: the C twin of
 * loop/managed.py ValveStates (the same rules, the same stamps). Only active drives the
 * valve with the law's output; inactive answers every sample with 0 V and, without
 * samples, repeats the 0 V every hold period; leaving active (deactivate, an error,
 * shutdown) sends one 0 V at once, stamped one tick past the last command.
 */
#include "lifecycle.h"

static const char *const NAMES[] = {"unconfigured", "inactive", "active", "finalized"};

int64_t ecu_failsafe_stamp_ns(int has_last, int64_t last_stamp_ns, int64_t elapsed_ns,
                              int64_t dt_ns) {
    int64_t base = has_last ? last_stamp_ns : -dt_ns;
    int64_t ticks = (elapsed_ns > 0 ? elapsed_ns : 0) / dt_ns;
    return base + (ticks > 1 ? ticks : 1) * dt_ns;
}

void ecu_valve_init(ecu_valve_states *v, int64_t dt_ns, int64_t hold_period_ns) {
    v->state = ECU_UNCONFIGURED;
    v->dt_ns = dt_ns;
    v->hold_period_ns = hold_period_ns;
    v->activations = v->zero_answers = v->held_zeros = 0;
    v->has_last = 0;
    v->last_stamp_ns = v->last_sent_ns = 0;
}

const char *ecu_valve_state_name(const ecu_valve_states *v) {
    return NAMES[v->state];
}

int ecu_valve_configured(const ecu_valve_states *v) {
    return v->state == ECU_INACTIVE || v->state == ECU_ACTIVE;
}

int ecu_valve_drives(const ecu_valve_states *v) {
    return v->state == ECU_ACTIVE;
}

static ecu_zero zero_now(ecu_valve_states *v, int64_t now_ns) {
    ecu_zero z;
    int64_t elapsed = v->has_last ? now_ns - v->last_sent_ns : 0;
    z.zero = 1;
    z.stamp_ns = ecu_failsafe_stamp_ns(v->has_last, v->last_stamp_ns, elapsed, v->dt_ns);
    v->has_last = 1;
    v->last_stamp_ns = z.stamp_ns;
    v->last_sent_ns = now_ns;
    return z;
}

static ecu_zero none(void) {
    ecu_zero z;
    z.zero = 0;
    z.stamp_ns = 0;
    return z;
}

void ecu_valve_configure(ecu_valve_states *v) {
    v->state = ECU_INACTIVE;
}

void ecu_valve_cleanup(ecu_valve_states *v) {
    v->state = ECU_UNCONFIGURED;
    v->has_last = 0;
}

void ecu_valve_activate(ecu_valve_states *v) {
    v->state = ECU_ACTIVE;
    v->activations++;
}

ecu_zero ecu_valve_deactivate(ecu_valve_states *v, int64_t now_ns) {
    v->state = ECU_INACTIVE;
    return zero_now(v, now_ns);
}

ecu_zero ecu_valve_shutdown(ecu_valve_states *v, int64_t now_ns) {
    ecu_primary_state was = v->state;
    v->state = ECU_FINALIZED;
    return was == ECU_UNCONFIGURED || was == ECU_FINALIZED ? none() : zero_now(v, now_ns);
}

ecu_zero ecu_valve_error(ecu_valve_states *v, int64_t now_ns) {
    ecu_primary_state was = v->state;
    ecu_zero z = was == ECU_UNCONFIGURED || was == ECU_FINALIZED ? none() : zero_now(v, now_ns);
    v->state = ECU_UNCONFIGURED;
    v->has_last = 0;
    return z;
}

double ecu_valve_answer(ecu_valve_states *v, int64_t stamp_ns, double law_u, int64_t now_ns) {
    v->has_last = 1;
    v->last_stamp_ns = stamp_ns;
    v->last_sent_ns = now_ns;
    if (v->state == ECU_ACTIVE) {
        return law_u;
    }
    v->zero_answers++;
    return 0.0;
}

ecu_zero ecu_valve_poll(ecu_valve_states *v, int64_t now_ns) {
    if (v->state != ECU_INACTIVE || !v->has_last
        || now_ns - v->last_sent_ns < v->hold_period_ns) {
        return none();
    }
    v->held_zeros++;
    return zero_now(v, now_ns);
}

int ecu_valve_next_deadline_ns(const ecu_valve_states *v, int64_t *deadline_ns) {
    if (v->state != ECU_INACTIVE || !v->has_last) {
        return 0;
    }
    *deadline_ns = v->last_sent_ns + v->hold_period_ns;
    return 1;
}
