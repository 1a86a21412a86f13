/*
 * ecu_controller's parameters, validated as pi_controller validates them: the run
 * settings with model.params.RunParams' ranges, controller.* by psr_ecu (the
 * ControllerParams ranges, in the library once), the node's own with
 * pi_controller's NodeParams. The messages are the Python ones ("dt: 1.0 is
 * outside [1e-05, 0.1] s"), so a bad file reads the same whichever controller runs.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ecu_node.h"

typedef enum { K_DOUBLE, K_INT, K_CHOICE, K_BOOL } kind;

typedef struct {
    const char *name;
    kind k;
    size_t off;
    double lo, hi;
    int lo_open;
    const char *unit;
    const char *const *choices;
    int whole;  /* RunParams: a float that must be a whole number */
} spec;

static const char *const CONFIGURATIONS[] = {"passive", "pneumatic", "integrated", NULL};
static const char *const MODES[] = {"lockstep", "realtime", NULL};
static const char *const SETTINGS[] = {"auto", "on", "off", NULL};
static const char *const PAIRINGS[] = {"auto", "exact", "newest", NULL};

#define OFF(f) offsetof(ecu_settings, f)

/* model.params.RunParams, in field order */
static const spec RUN[] = {
    {"configuration", K_CHOICE, OFF(configuration), 0, 0, 0, "", CONFIGURATIONS, 0},
    {"duration", K_DOUBLE, OFF(duration), 0.0, 1e6, 1, "s", NULL, 0},
    {"dt", K_DOUBLE, OFF(dt), 1e-5, 0.1, 0, "s", NULL, 0},
    {"substeps", K_DOUBLE, OFF(substeps), 0.0, 1000.0, 0, "", NULL, 1},
    {"mode", K_CHOICE, OFF(mode), 0, 0, 0, "", MODES, 0},
    {"actuation_delay_ticks", K_DOUBLE, OFF(actuation_delay_ticks), -1.0, 100.0, 0, "ticks",
     NULL, 1},
};

/* pi_controller.NODE_PARAMS, in its order */
static const spec NODE[] = {
    {"sched_priority", K_INT, OFF(sched_priority), 0, 99, 0, "", NULL, 0},
    {"sched_slice_us", K_INT, OFF(sched_slice_us), 0, 100000, 0, "us", NULL, 0},
    {"cpu_affinity", K_CHOICE, OFF(cpu_affinity), 0, 0, 0, "", SETTINGS, 0},
    {"cpu_wake_latency", K_CHOICE, OFF(cpu_wake_latency), 0, 0, 0, "", SETTINGS, 0},
    {"timer_slack_ns", K_INT, OFF(timer_slack_ns), 1, 1e8, 0, "ns", NULL, 0},
    {"stale_ticks", K_INT, OFF(stale_ticks), 1, 1e6, 0, "ticks", NULL, 0},
    {"max_abs_accel", K_DOUBLE, OFF(max_abs_accel), 1e-3, 1e6, 0, "m/s^2", NULL, 0},
    {"failsafe_period", K_DOUBLE, OFF(failsafe_period), 1e-3, 60.0, 0, "s", NULL, 0},
    {"wait_valve_subscribers", K_INT, OFF(wait_valve_subscribers), -1, 100, 0, "", NULL, 0},
    {"actuator_pairing", K_CHOICE, OFF(actuator_pairing), 0, 0, 0, "", PAIRINGS, 0},
    {"actuator_max_age_ticks", K_INT, OFF(actuator_max_age_ticks), 0, 1000, 0, "ticks", NULL, 0},
    {"start_timeout", K_DOUBLE, OFF(start_timeout), 0.0, 1e6, 0, "s", NULL, 0},
    {"idle_timeout", K_DOUBLE, OFF(idle_timeout), 0.0, 1e6, 0, "s", NULL, 0},
    {"autostart", K_BOOL, OFF(autostart), 0, 1, 0, "", NULL, 0},
};

#define N_RUN (sizeof RUN / sizeof RUN[0])
#define N_NODE (sizeof NODE / sizeof NODE[0])

#define GOFF(f) offsetof(psr_ecu_gains, f)
/* controller.* after law, in ControllerParams' field order (all doubles) */
static const struct {
    const char *name;
    size_t off;
} GAINS[] = {
    {"kp", GOFF(kp)}, {"Ti", GOFF(Ti)}, {"Td", GOFF(Td)}, {"a_ref", GOFF(a_ref)},
    {"u_min", GOFF(u_min)}, {"u_max", GOFF(u_max)}, {"anti_windup", GOFF(anti_windup)},
    {"height_gain", GOFF(height_gain)}, {"height_Ti", GOFF(height_Ti)},
    {"sky_damping", GOFF(sky_damping)}, {"velocity_leak", GOFF(velocity_leak)},
    {"accel_bias_time", GOFF(accel_bias_time)}, {"force_gain", GOFF(force_gain)},
    {"travel_rate_gain", GOFF(travel_rate_gain)}, {"relative_damping", GOFF(relative_damping)},
    {"force_Ti", GOFF(force_Ti)}, {"force_leak", GOFF(force_leak)},
};
#define N_GAINS (sizeof GAINS / sizeof GAINS[0])

/* names rclpy declares itself, accepted and left alone */
static const char *const RCL_OWN[] = {"use_sim_time", "start_type_description_service", NULL};

void ecu_settings_default(ecu_settings *s) {
    memset(s, 0, sizeof *s);
    strcpy(s->configuration, "integrated");
    s->duration = 10.0;
    s->dt = 1e-3;
    s->substeps = 0.0;
    strcpy(s->mode, "lockstep");
    s->actuation_delay_ticks = -1.0;
    s->sched_priority = 0;
    s->sched_slice_us = 100;  /* scheduling.SLICE_DEFAULT_US */
    strcpy(s->cpu_affinity, "auto");
    strcpy(s->cpu_wake_latency, "auto");
    s->timer_slack_ns = 50000;  /* the kernel's default for a normal thread */
    s->stale_ticks = 10;
    s->max_abs_accel = 500.0;
    s->failsafe_period = 0.1;
    s->wait_valve_subscribers = -1;
    strcpy(s->actuator_pairing, "auto");
    s->actuator_max_age_ticks = 10;
    s->start_timeout = 0.0;
    s->idle_timeout = 0.0;
    s->autostart = 1;
    psr_ecu_gains_default(&s->gains);
}

/* -- Python's repr, for the messages --------------------------------------------- */

void ecu_repr_double(double x, char *out, size_t size) {
    char buf[40], *e;
    int p, exp10;
    if (isnan(x)) {
        snprintf(out, size, "nan");
        return;
    }
    if (isinf(x)) {
        snprintf(out, size, x > 0 ? "inf" : "-inf");
        return;
    }
    for (p = 1; p <= 17; p++) {  /* the shortest digits that read back as x */
        snprintf(buf, sizeof buf, "%.*e", p - 1, x);
        if (strtod(buf, NULL) == x) {
            break;
        }
    }
    if (p > 17) {
        p = 17;
        snprintf(buf, sizeof buf, "%.*e", p - 1, x);
    }
    e = strchr(buf, 'e');
    exp10 = e != NULL ? atoi(e + 1) : 0;
    if (exp10 >= -4 && exp10 < 16) {
        int decimals = p - 1 - exp10;
        snprintf(out, size, "%.*f", decimals > 0 ? decimals : 0, x);
        if (strchr(out, '.') == NULL && strlen(out) + 2 < size) {
            strcat(out, ".0");
        }
        return;
    }
    snprintf(out, size, "%s", buf);  /* 1.5e-05, 1e+16: C's %e is Python's repr there */
}

void ecu_repr(const ecu_value *v, char *out, size_t size) {
    switch (v->kind) {
    case ECU_V_BOOL:
        snprintf(out, size, v->b ? "True" : "False");
        break;
    case ECU_V_INT:
        snprintf(out, size, "%lld", (long long)v->i);
        break;
    case ECU_V_DOUBLE:
        ecu_repr_double(v->d, out, size);
        break;
    case ECU_V_STRING:
        snprintf(out, size, strchr(v->s, '\'') != NULL && strchr(v->s, '"') == NULL
                 ? "\"%s\"" : "'%s'", v->s);
        break;
    case ECU_V_ARRAY:
        snprintf(out, size, "%s", v->s);
        break;
    default:
        snprintf(out, size, "None");
        break;
    }
}

/* -- checks ------------------------------------------------------------------------ */

static const char *owner_sep(const char *owner) {
    return owner[0] != '\0' ? "." : "";
}

static void range_text(double lo, double hi, int lo_open, const char *unit, char *out,
                       size_t size) {
    snprintf(out, size, "%s%g, %g]%s%s", lo_open ? "(" : "[", lo, hi, unit[0] ? " " : "", unit);
}

/* model.params.FieldSpec.check of a number (x already a float) */
static int check_number(const char *owner, const char *name, double x, double lo, double hi,
                        int lo_open, const char *unit, char *msg, size_t size) {
    char r[40], range[80];
    ecu_repr_double(x, r, sizeof r);
    if (isnan(x) || (isinf(x) && !((x > 0 && isinf(hi) && hi > 0) || (x < 0 && isinf(lo) && lo < 0)))) {
        snprintf(msg, size, "%s%s%s: %s is not a finite number", owner, owner_sep(owner), name, r);
        return -1;
    }
    if (!(lo_open ? x > lo : x >= lo) || x > hi) {
        range_text(lo, hi, lo_open, unit, range, sizeof range);
        snprintf(msg, size, "%s%s%s: %s is outside %s", owner, owner_sep(owner), name, r, range);
        return -1;
    }
    return 0;
}

static int check_choice(const char *owner, const char *name, const ecu_value *v,
                        const char *const *choices, char *dst, size_t dst_size, char *msg,
                        size_t size) {
    size_t i;
    char r[200], allowed[120] = "";
    if (v->kind == ECU_V_STRING) {
        for (i = 0; choices[i] != NULL; i++) {
            if (strcmp(v->s, choices[i]) == 0) {
                snprintf(dst, dst_size, "%s", v->s);
                return 0;
            }
        }
    }
    for (i = 0; choices[i] != NULL; i++) {
        if (i > 0) {
            strcat(allowed, ", ");
        }
        strcat(allowed, choices[i]);
    }
    ecu_repr(v, r, sizeof r);
    snprintf(msg, size, "%s%s%s: %s is not one of %s", owner, owner_sep(owner), name, r, allowed);
    return -1;
}

/* a float field: an int is promoted (YAML 2 for 2.0), a bool or string is not a number */
static int as_double(const char *owner, const char *name, const ecu_value *v, double *x,
                     char *msg, size_t size) {
    char r[200];
    if (v->kind == ECU_V_DOUBLE) {
        *x = v->d;
        return 0;
    }
    if (v->kind == ECU_V_INT) {
        *x = (double)v->i;
        return 0;
    }
    ecu_repr(v, r, sizeof r);
    snprintf(msg, size, "%s%s%s: %s is not a number", owner, owner_sep(owner), name, r);
    return -1;
}

static int check_spec(const spec *sp, const ecu_value *v, ecu_settings *s, char *msg,
                      size_t size) {
    char *base = (char *)s;
    char r[200];
    double x;
    switch (sp->k) {
    case K_CHOICE:
        return check_choice("", sp->name, v, sp->choices, base + sp->off, 16, msg, size);
    case K_BOOL:
        if (v->kind != ECU_V_BOOL) {
            ecu_repr(v, r, sizeof r);
            snprintf(msg, size, "%s: %s is not true/false", sp->name, r);
            return -1;
        }
        memcpy(base + sp->off, &v->b, sizeof v->b);
        return 0;
    case K_INT:
        if (v->kind != ECU_V_INT) {
            ecu_repr(v, r, sizeof r);
            snprintf(msg, size, "%s: %s is not an integer", sp->name, r);
            return -1;
        }
        if (check_number("", sp->name, (double)v->i, sp->lo, sp->hi, sp->lo_open, sp->unit, msg,
                         size) != 0) {
            return -1;
        }
        memcpy(base + sp->off, &v->i, sizeof v->i);
        return 0;
    default:
        if (as_double("", sp->name, v, &x, msg, size) != 0
            || check_number("", sp->name, x, sp->lo, sp->hi, sp->lo_open, sp->unit, msg,
                            size) != 0) {
            return -1;
        }
        memcpy(base + sp->off, &x, sizeof x);
        return 0;
    }
}

int ecu_gains_message(const psr_ecu_error *err, const psr_ecu_gains *g, char *msg,
                      size_t size) {
    char r[40], r2[40];
    const char *name = psr_ecu_status_param(err->status);
    ecu_repr_double(err->value, r, sizeof r);
    switch (err->reason) {
    case PSR_ECU_REASON_NOT_FINITE:
        snprintf(msg, size, "%s: %s is not a finite number", name, r);
        break;
    case PSR_ECU_REASON_OUTSIDE:
        snprintf(msg, size, "%s: %s is outside %s", name, r, psr_ecu_status_range(err->status));
        break;
    case PSR_ECU_REASON_IN_FLIGHT:
        snprintf(msg, size, "controller.law: %s cannot change in flight", psr_ecu_law_name(g->law));
        break;
    case PSR_ECU_REASON_NOT_BELOW:
        ecu_repr_double(g->u_min, r, sizeof r);
        ecu_repr_double(g->u_max, r2, sizeof r2);
        snprintf(msg, size, "controller.u_min: %s must be below u_max %s", r, r2);
        break;
    default:
        snprintf(msg, size, "%s: %s refused", name, r);
        break;
    }
    return -1;
}

/* -- names ------------------------------------------------------------------------- */

/* which slot a name fills: 0..N_RUN-1 run, then node, then controller (law first) */
#define SLOT_NODE N_RUN
#define SLOT_LAW (N_RUN + N_NODE)
#define SLOT_GAINS (SLOT_LAW + 1)
#define N_SLOTS (SLOT_GAINS + N_GAINS)
#define SLOT_IGNORED (-2)
#define SLOT_UNKNOWN (-1)

static int slot_of(const char *name) {
    size_t i;
    for (i = 0; i < N_RUN; i++) {
        if (strcmp(name, RUN[i].name) == 0) {
            return (int)i;
        }
    }
    for (i = 0; i < N_NODE; i++) {
        if (strcmp(name, NODE[i].name) == 0) {
            return (int)(SLOT_NODE + i);
        }
    }
    if (strncmp(name, "controller.", 11) == 0) {
        if (strcmp(name + 11, "law") == 0) {
            return (int)SLOT_LAW;
        }
        for (i = 0; i < N_GAINS; i++) {
            if (strcmp(name + 11, GAINS[i].name) == 0) {
                return (int)(SLOT_GAINS + i);
            }
        }
        return SLOT_UNKNOWN;
    }
    for (i = 0; RCL_OWN[i] != NULL; i++) {
        if (strcmp(name, RCL_OWN[i]) == 0) {
            return SLOT_IGNORED;
        }
    }
    if (strncmp(name, "qos_overrides.", 14) == 0) {
        return SLOT_IGNORED;
    }
    return SLOT_UNKNOWN;
}

int ecu_settings_apply(ecu_settings *s, const ecu_value *values, size_t n,
                       const char *node_name, char *msg, size_t msg_size) {
    const ecu_value *slot[N_SLOTS];
    const char *unknown = NULL;
    psr_ecu_error err;
    size_t i;
    for (i = 0; i < N_SLOTS; i++) {
        slot[i] = NULL;
    }
    for (i = 0; i < n; i++) {  /* later values win, as rcl's own order of overrides */
        int k = slot_of(values[i].name);
        if (k >= 0) {
            slot[k] = &values[i];
        } else if (k == SLOT_UNKNOWN && (unknown == NULL || strcmp(values[i].name, unknown) < 0)) {
            unknown = values[i].name;  /* the first in sorted order, as check_known */
        }
    }
    if (unknown != NULL) {
        snprintf(msg, msg_size, "%s.%s: unknown parameter", node_name, unknown);
        return -1;
    }
    /* the run settings first (RunParams), then the controller group, then the node's */
    for (i = 0; i < N_RUN; i++) {
        if (slot[i] != NULL && check_spec(&RUN[i], slot[i], s, msg, msg_size) != 0) {
            return -1;
        }
    }
    for (i = 0; i < N_RUN; i++) {
        if (RUN[i].whole) {
            double x;
            char r[40];
            memcpy(&x, (char *)s + RUN[i].off, sizeof x);
            if (x != floor(x)) {
                ecu_repr_double(x, r, sizeof r);
                snprintf(msg, msg_size, "%s: %s is not a whole number", RUN[i].name, r);
                return -1;
            }
        }
    }
    if (slot[SLOT_LAW] != NULL) {
        static const char *const LAWS[] = {"pi", "pi_ride_height", "skyhook", NULL};
        char law[16];
        if (check_choice("controller", "law", slot[SLOT_LAW], LAWS, law, sizeof law, msg,
                         msg_size) != 0) {
            return -1;
        }
        psr_ecu_law_parse(law, &s->gains.law);
    }
    for (i = 0; i < N_GAINS; i++) {
        double x;
        if (slot[SLOT_GAINS + i] == NULL) {
            continue;
        }
        if (as_double("controller", GAINS[i].name, slot[SLOT_GAINS + i], &x, msg, msg_size) != 0) {
            return -1;
        }
        memcpy((char *)&s->gains + GAINS[i].off, &x, sizeof x);
    }
    if (psr_ecu_check_gains(&s->gains, &err) != PSR_ECU_OK) {
        return ecu_gains_message(&err, &s->gains, msg, msg_size);
    }
    for (i = 0; i < N_NODE; i++) {
        if (slot[SLOT_NODE + i] != NULL
            && check_spec(&NODE[i], slot[SLOT_NODE + i], s, msg, msg_size) != 0) {
            return -1;
        }
    }
    return 0;
}

/* -- while running (the parameter services) -------------------------------------------- */

int ecu_gains_set_field(psr_ecu_gains *g, const char *field, double x) {
    size_t i;
    for (i = 0; i < N_GAINS; i++) {
        if (strcmp(field, GAINS[i].name) == 0) {
            memcpy((char *)g + GAINS[i].off, &x, sizeof x);
            return 0;
        }
    }
    return -1;
}

int ecu_settings_get(const ecu_settings *s, const char *name, ecu_value *out) {
    const char *base = (const char *)s;
    const spec *sp = NULL;
    int k = slot_of(name);
    memset(out, 0, sizeof *out);
    out->name = name;
    if (k < 0) {
        return -1;
    }
    if ((size_t)k < N_RUN) {
        sp = &RUN[k];
    } else if ((size_t)k < SLOT_LAW) {
        sp = &NODE[(size_t)k - SLOT_NODE];
    } else if ((size_t)k == SLOT_LAW) {
        out->kind = ECU_V_STRING;
        out->s = psr_ecu_law_name(s->gains.law);
        return 0;
    } else {
        out->kind = ECU_V_DOUBLE;
        memcpy(&out->d, (const char *)&s->gains + GAINS[(size_t)k - SLOT_GAINS].off, sizeof out->d);
        return 0;
    }
    switch (sp->k) {
    case K_CHOICE:
        out->kind = ECU_V_STRING;
        out->s = base + sp->off;
        break;
    case K_BOOL:
        out->kind = ECU_V_BOOL;
        memcpy(&out->b, base + sp->off, sizeof out->b);
        break;
    case K_INT:
        out->kind = ECU_V_INT;
        memcpy(&out->i, base + sp->off, sizeof out->i);
        break;
    default:
        out->kind = ECU_V_DOUBLE;
        memcpy(&out->d, base + sp->off, sizeof out->d);
        break;
    }
    return 0;
}
