/*
 * Validation and names: model.params.ControllerParams' ranges (FieldSpec.check)
 * and pi_controller's guard parameters, and the constants init derives.
 * The only file of the library that calls libm (exp, nearbyint).
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "psr_ecu.h"
#include "psr_ecu_internal.h"

/* one numeric parameter: FieldSpec(lo, hi, unit, lo_open) and its range text */
typedef struct {
    psr_ecu_status status;
    const char *name;
    size_t offset;       /* in psr_ecu_gains (gains only) */
    double lo, hi;
    int lo_open;
    const char *range;   /* FieldSpec.range_text(): f"{left}{lo:g}, {hi:g}]{unit}" */
} field_spec;

#define GAIN(st, name, field, lo, hi, open, range) \
    { st, name, offsetof(psr_ecu_gains, field), lo, hi, open, range }

/* ControllerParams' fields after law, in its order (the first bad one is named) */
static const field_spec GAIN_SPECS[] = {
    GAIN(PSR_ECU_BAD_KP, "controller.kp", kp, 0.0, 1e9, 0, "[0, 1e+09] V/(m/s^2)"),
    GAIN(PSR_ECU_BAD_TI, "controller.Ti", Ti, 0.0, INFINITY, 1, "(0, inf] s"),
    GAIN(PSR_ECU_BAD_TD, "controller.Td", Td, 0.0, 1e3, 0, "[0, 1000] s"),
    GAIN(PSR_ECU_BAD_A_REF, "controller.a_ref", a_ref, -1e3, 1e3, 0, "[-1000, 1000] m/s^2"),
    GAIN(PSR_ECU_BAD_U_MIN, "controller.u_min", u_min, -INFINITY, 0.0, 0, "[-inf, 0] V"),
    GAIN(PSR_ECU_BAD_U_MAX, "controller.u_max", u_max, 0.0, INFINITY, 0, "[0, inf] V"),
    GAIN(PSR_ECU_BAD_ANTI_WINDUP, "controller.anti_windup", anti_windup, 0.0, 1.0, 0, "[0, 1]"),
    GAIN(PSR_ECU_BAD_HEIGHT_GAIN, "controller.height_gain", height_gain, -1e6, 1e6, 0,
         "[-1e+06, 1e+06] V/m"),
    GAIN(PSR_ECU_BAD_HEIGHT_TI, "controller.height_Ti", height_Ti, 0.0, INFINITY, 1,
         "(0, inf] s"),
    GAIN(PSR_ECU_BAD_SKY_DAMPING, "controller.sky_damping", sky_damping, 0.0, 1e7, 0,
         "[0, 1e+07] N*s/m"),
    GAIN(PSR_ECU_BAD_VELOCITY_LEAK, "controller.velocity_leak", velocity_leak, 0.0, 1e4, 1,
         "(0, 10000] s"),
    GAIN(PSR_ECU_BAD_ACCEL_BIAS_TIME, "controller.accel_bias_time", accel_bias_time, 0.0,
         INFINITY, 1, "(0, inf] s"),
    GAIN(PSR_ECU_BAD_FORCE_GAIN, "controller.force_gain", force_gain, 0.0, 1.0, 0,
         "[0, 1] V/N"),
    GAIN(PSR_ECU_BAD_TRAVEL_RATE_GAIN, "controller.travel_rate_gain", travel_rate_gain, -1e4,
         1e4, 0, "[-10000, 10000] V/(m/s)"),
    GAIN(PSR_ECU_BAD_RELATIVE_DAMPING, "controller.relative_damping", relative_damping, -1e7,
         1e7, 0, "[-1e+07, 1e+07] N*s/m"),
    GAIN(PSR_ECU_BAD_FORCE_TI, "controller.force_Ti", force_Ti, 0.0, INFINITY, 1, "(0, inf] s"),
    GAIN(PSR_ECU_BAD_FORCE_LEAK, "controller.force_leak", force_leak, 0.0, INFINITY, 1,
         "(0, inf] s"),
};

/* RunParams.dt and pi_controller's NodeParams (offset unused) */
static const field_spec DT_SPEC =
    { PSR_ECU_BAD_DT, "dt", 0, 1e-5, 0.1, 0, "[1e-05, 0.1] s" };
static const field_spec ACCEL_SPEC =
    { PSR_ECU_BAD_MAX_ABS_ACCEL, "max_abs_accel", 0, 1e-3, 1e6, 0, "[0.001, 1e+06] m/s^2" };
static const field_spec STALE_SPEC =
    { PSR_ECU_BAD_STALE_TICKS, "stale_ticks", 0, 1.0, 1e6, 0, "[1, 1e+06] ticks" };
static const field_spec PERIOD_SPEC =
    { PSR_ECU_BAD_FAILSAFE_PERIOD, "failsafe_period", 0, 1e-3, 60.0, 0, "[0.001, 60] s" };

static const char *const LAW_NAMES[PSR_ECU_LAW_COUNT] = {"pi", "pi_ride_height", "skyhook"};

static const char *const VERDICT_NAMES[PSR_ECU_VERDICT_COUNT] = {
    "accepted", "resumed", "non_finite", "out_of_range", "duplicate", "out_of_order"};

static psr_ecu_status fail(psr_ecu_error *err, psr_ecu_status status, psr_ecu_reason reason,
                           double value)
{
    if (err != NULL) {
        err->status = status;
        err->reason = reason;
        err->value = value;
    }
    return status;
}

/* FieldSpec.check: NaN, or an infinity beyond the range, is not finite; then the range */
static psr_ecu_status check_field(const field_spec *f, double value, psr_ecu_error *err)
{
    int low_ok;
    if (isnan(value) || (isinf(value) && !((value > 0.0 && f->hi == INFINITY)
                                           || (value < 0.0 && f->lo == -INFINITY)))) {
        return fail(err, f->status, PSR_ECU_REASON_NOT_FINITE, value);
    }
    low_ok = f->lo_open ? value > f->lo : value >= f->lo;
    if (!low_ok || value > f->hi) {
        return fail(err, f->status, PSR_ECU_REASON_OUTSIDE, value);
    }
    return PSR_ECU_OK;
}

static double gain_at(const psr_ecu_gains *g, size_t offset)
{
    double value;
    memcpy(&value, (const unsigned char *)g + offset, sizeof value);
    return value;
}

void psr_ecu_gains_default(psr_ecu_gains *g)
{
    if (g == NULL) {
        return;
    }
    g->law = PSR_ECU_LAW_PI;
    g->kp = 0.0;
    g->Ti = 1.0;
    g->Td = 0.0;
    g->a_ref = 0.0;
    g->u_min = -INFINITY;
    g->u_max = INFINITY;
    g->anti_windup = 1.0;
    g->height_gain = 0.0;
    g->height_Ti = 5.0;
    g->sky_damping = 0.0;
    g->velocity_leak = 1.0;
    g->accel_bias_time = 10.0;
    g->force_gain = 0.0;
    g->travel_rate_gain = 0.0;
    g->relative_damping = 0.0;
    g->force_Ti = INFINITY;
    g->force_leak = INFINITY;
}

void psr_ecu_params_default(psr_ecu_params *p)
{
    if (p == NULL) {
        return;
    }
    psr_ecu_gains_default(&p->gains);
    p->dt = 1e-3;
    p->max_abs_accel = 500.0;
    p->stale_ticks = 10;
    p->failsafe_period = 0.1;
    p->judged = 1;
}

psr_ecu_status psr_ecu_check_gains(const psr_ecu_gains *g, psr_ecu_error *err)
{
    size_t i;
    if (g == NULL) {
        return fail(err, PSR_ECU_BAD_NULL, PSR_ECU_REASON_NULL, 0.0);
    }
    if ((int)g->law < 0 || (int)g->law >= (int)PSR_ECU_LAW_COUNT) {
        return fail(err, PSR_ECU_BAD_LAW, PSR_ECU_REASON_NOT_ONE_OF, (double)g->law);
    }
    for (i = 0; i < sizeof GAIN_SPECS / sizeof GAIN_SPECS[0]; ++i) {
        psr_ecu_status s = check_field(&GAIN_SPECS[i], gain_at(g, GAIN_SPECS[i].offset), err);
        if (s != PSR_ECU_OK) {
            return s;
        }
    }
    if (g->u_min >= g->u_max) {
        return fail(err, PSR_ECU_BAD_U_ORDER, PSR_ECU_REASON_NOT_BELOW, g->u_min);
    }
    return fail(err, PSR_ECU_OK, PSR_ECU_REASON_NONE, 0.0);
}

psr_ecu_status psr_ecu_check_params(const psr_ecu_params *p, psr_ecu_error *err)
{
    psr_ecu_status s;
    if (p == NULL) {
        return fail(err, PSR_ECU_BAD_NULL, PSR_ECU_REASON_NULL, 0.0);
    }
    s = psr_ecu_check_gains(&p->gains, err);
    if (s == PSR_ECU_OK) {
        s = check_field(&DT_SPEC, p->dt, err);
    }
    if (s == PSR_ECU_OK) {
        s = check_field(&ACCEL_SPEC, p->max_abs_accel, err);
    }
    if (s == PSR_ECU_OK) {
        s = check_field(&STALE_SPEC, (double)p->stale_ticks, err);
    }
    if (s == PSR_ECU_OK) {
        s = check_field(&PERIOD_SPEC, p->failsafe_period, err);
    }
    return s;
}

static const field_spec *spec_of(psr_ecu_status s)
{
    size_t i;
    for (i = 0; i < sizeof GAIN_SPECS / sizeof GAIN_SPECS[0]; ++i) {
        if (GAIN_SPECS[i].status == s) {
            return &GAIN_SPECS[i];
        }
    }
    switch (s) {
    case PSR_ECU_BAD_DT: return &DT_SPEC;
    case PSR_ECU_BAD_MAX_ABS_ACCEL: return &ACCEL_SPEC;
    case PSR_ECU_BAD_STALE_TICKS: return &STALE_SPEC;
    case PSR_ECU_BAD_FAILSAFE_PERIOD: return &PERIOD_SPEC;
    default: return NULL;
    }
}

const char *psr_ecu_status_param(psr_ecu_status s)
{
    const field_spec *f = spec_of(s);
    if (f != NULL) {
        return f->name;
    }
    switch (s) {
    case PSR_ECU_BAD_LAW:
    case PSR_ECU_BAD_LAW_CHANGE: return "controller.law";
    case PSR_ECU_BAD_U_ORDER: return "controller.u_min";
    case PSR_ECU_BAD_NULL: return "(null argument)";
    default: return "";
    }
}

const char *psr_ecu_status_range(psr_ecu_status s)
{
    const field_spec *f = spec_of(s);
    return f != NULL ? f->range : "";
}

const char *psr_ecu_law_name(psr_ecu_law law)
{
    if ((int)law < 0 || (int)law >= (int)PSR_ECU_LAW_COUNT) {
        return NULL;
    }
    return LAW_NAMES[law];
}

psr_ecu_status psr_ecu_law_parse(const char *name, psr_ecu_law *law)
{
    int i;
    if (name == NULL || law == NULL) {
        return PSR_ECU_BAD_NULL;
    }
    for (i = 0; i < (int)PSR_ECU_LAW_COUNT; ++i) {
        if (strcmp(name, LAW_NAMES[i]) == 0) {
            *law = (psr_ecu_law)i;
            return PSR_ECU_OK;
        }
    }
    return PSR_ECU_BAD_LAW;
}

int psr_ecu_law_needs_actuator_state(psr_ecu_law law)
{
    return law == PSR_ECU_LAW_PI_RIDE_HEIGHT || law == PSR_ECU_LAW_SKYHOOK;
}

const char *psr_ecu_verdict_name(psr_ecu_verdict v)
{
    if ((int)v < 0 || (int)v >= (int)PSR_ECU_VERDICT_COUNT) {
        return "";
    }
    return VERDICT_NAMES[v];
}

size_t psr_ecu_state_size(void)
{
    return sizeof(psr_ecu_state);
}

/* laws.py's _inv: an infinite time disables its term */
static double inv(double t)
{
    return isinf(t) ? 0.0 : 1.0 / t;
}

/*
 * The per-tick constants, each computed in double as the Python law computes
 * it on every update (so a double build gets the very same numbers), then
 * stored as psr_real.
 */
void psr_ecu_apply_gains_(psr_ecu_state *st, const psr_ecu_gains *g)
{
    const double dt = (double)st->dt;
    st->gains = *g;
    st->kp = (psr_real)g->kp;
    st->Td = (psr_real)g->Td;
    st->a_ref = (psr_real)g->a_ref;
    st->u_min = (psr_real)g->u_min;
    st->u_max = (psr_real)g->u_max;
    st->anti_windup = (psr_real)g->anti_windup;
    st->height_gain = (psr_real)g->height_gain;
    st->sky_damping = (psr_real)g->sky_damping;
    st->force_gain = (psr_real)g->force_gain;
    st->travel_rate_gain = (psr_real)g->travel_rate_gain;
    st->relative_damping = (psr_real)g->relative_damping;
    st->inv_ti = (psr_real)inv(g->Ti);
    st->inv_height_ti = (psr_real)inv(g->height_Ti);
    st->ki_f = (psr_real)(g->force_gain * inv(g->force_Ti));
    st->ki_h = (psr_real)(g->height_gain * inv(g->height_Ti));
    st->keep_bias = (psr_real)exp(-dt / g->accel_bias_time);
    st->leak_v = (psr_real)exp(-dt / g->velocity_leak);
    st->leak_f = (psr_real)exp(-dt / g->force_leak);
    st->aw_on = g->anti_windup >= 0.5;
    st->has_ki_f = st->ki_f != 0;
}

psr_ecu_status psr_ecu_init(psr_ecu_state *st, const psr_ecu_params *p, psr_ecu_error *err)
{
    psr_ecu_status s;
    int64_t repeat;
    if (st == NULL) {
        return fail(err, PSR_ECU_BAD_NULL, PSR_ECU_REASON_NULL, 0.0);
    }
    s = psr_ecu_check_params(p, err);
    if (s != PSR_ECU_OK) {
        return s;
    }
    memset(st, 0, sizeof *st);
    st->dt = (psr_real)p->dt;
    /* SuspensionNode.dt_ns: Python's round() is half to even, as nearbyint's default */
    st->dt_ns = (int64_t)nearbyint(p->dt * 1e9);
    psr_ecu_apply_gains_(st, &p->gains);
    st->max_abs_accel = (psr_real)p->max_abs_accel;
    st->judged = p->judged != 0;
    st->stale_after_ns = p->stale_ticks * st->dt_ns;
    /* pi_controller: max(int(failsafe_period * 1e9), 1), int() truncating */
    repeat = (int64_t)(p->failsafe_period * 1e9);
    st->repeat_period_ns = repeat > 1 ? repeat : 1;
    st->gate_state = PSR_ECU_WAITING;
    st->wd_state = PSR_ECU_WAITING;
    return PSR_ECU_OK;
}

psr_ecu_status psr_ecu_set_gains(psr_ecu_state *st, const psr_ecu_gains *g, psr_ecu_error *err)
{
    psr_ecu_status s;
    if (st == NULL || g == NULL) {
        return fail(err, PSR_ECU_BAD_NULL, PSR_ECU_REASON_NULL, 0.0);
    }
    /* law.set_gains refuses a law change before it validates the rest */
    if (g->law != st->gains.law) {
        return fail(err, PSR_ECU_BAD_LAW_CHANGE, PSR_ECU_REASON_IN_FLIGHT, (double)g->law);
    }
    s = psr_ecu_check_gains(g, err);
    if (s != PSR_ECU_OK) {
        return s;
    }
    psr_ecu_apply_gains_(st, g);
    return PSR_ECU_OK;
}

void psr_ecu_get_gains(const psr_ecu_state *st, psr_ecu_gains *out)
{
    if (st != NULL && out != NULL) {
        *out = st->gains;
    }
}
