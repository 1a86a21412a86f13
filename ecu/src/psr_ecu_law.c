/*
 * The valve-voltage laws of model/laws.py (pi = model/controller.py's
 * PIDController), written in the Python arithmetic order so that a double
 * build gives the same bits: every sum and product below is evaluated left
 * to right as Python evaluates it, and -ffp-contract=off keeps the compiler
 * from fusing a multiply into an add. Per-tick code: no library call.
 */
#include "psr_ecu.h"
#include "psr_ecu_internal.h"

/* Python's min(max(u, u_min), u_max): max keeps u unless u_min > u, min keeps it
   unless u_max < it (a NaN passes through, as in Python) */
static psr_real clip(const psr_ecu_state *st, psr_real u)
{
    psr_real v = st->u_min > u ? st->u_min : u;
    return st->u_max < v ? st->u_max : v;
}

static int outside(const psr_ecu_state *st, psr_real u)
{
    return !(st->u_min <= u && u <= st->u_max);
}

/* ControlLaw._clamp */
static psr_real clamp(psr_ecu_state *st, psr_real u)
{
    st->law.saturated = outside(st, u);
    st->law.limited = st->law.saturated || st->held_flag;
    st->held_flag = 0;
    st->law.output = clip(st, u);
    return st->law.output;
}

/* ControlLaw._may_integrate: not while saturated and push drives u further out */
static int may_integrate(psr_ecu_state *st, psr_real u, psr_real push)
{
    if (!st->aw_on) {
        return 1;
    }
    if ((u > st->u_max && push > 0) || (u < st->u_min && push < 0)) {
        st->held_flag = 1;
        return 0;
    }
    return 1;
}

/* PIDController.update (PILaw: saturated and limited are the PID's flag) */
static psr_real pi_update(psr_ecu_state *st, psr_real a)
{
    psr_ecu_law_status *l = &st->law;
    const psr_real dt = st->dt;
    const psr_real error = st->a_ref - a;
    const psr_real derivative = l->has_last_error ? (error - l->last_error) / dt : 0;
    psr_real integral, u;
    l->last_error = error;
    l->has_last_error = 1;
    integral = l->accel_integral + error * dt;
    u = st->kp * (error + st->inv_ti * integral + st->Td * derivative);
    l->saturated = outside(st, u);
    if (l->saturated && st->aw_on) {
        if ((u > st->u_max && error > 0) || (u < st->u_min && error < 0)) {
            integral = l->accel_integral;
            u = st->kp * (error + st->inv_ti * integral + st->Td * derivative);
        }
    }
    l->accel_integral = integral;
    l->output = clip(st, u);
    l->limited = l->saturated;
    return l->output;
}

/* PIRideHeightLaw.update */
static psr_real ride_height_update(psr_ecu_state *st, psr_real a, psr_real s)
{
    psr_ecu_law_status *l = &st->law;
    const psr_real dt = st->dt;
    const psr_real e = st->a_ref - a;
    const psr_real de = l->has_last_error ? (e - l->last_error) / dt : 0;
    psr_real i_e, i_s, u;
    l->last_error = e;
    l->has_last_error = 1;
    i_e = l->accel_integral + e * dt;
    i_s = l->travel_integral + s * dt;
    u = st->kp * (e + st->inv_ti * i_e + st->Td * de)
        + st->height_gain * (s + st->inv_height_ti * i_s);
    if (!may_integrate(st, u, e)) {
        u -= st->kp * st->inv_ti * e * dt;
        i_e = l->accel_integral;
    }
    if (!may_integrate(st, u, st->height_gain * s)) {
        u -= st->height_gain * st->inv_height_ti * s * dt;
        i_s = l->travel_integral;
    }
    l->accel_integral = i_e;
    l->travel_integral = i_s;
    return clamp(st, u);
}

/* SkyhookLaw.update's output(travel): u, and W_F with its input */
static psr_real skyhook_output(const psr_ecu_state *st, psr_real base, psr_real error,
                               psr_real s, psr_real travel, psr_real *w, psr_real *total)
{
    if (!st->has_ki_f) {
        *w = 0;
        *total = 0;
        return base + st->ki_h * travel;
    }
    *total = error + (st->height_gain * s + st->ki_h * travel) / st->force_gain;
    *w = st->leak_f * st->law.force_integral + *total * st->dt;
    return base + st->ki_h * travel + st->ki_f * *w;
}

/* SkyhookLaw.update */
static psr_real skyhook_update(psr_ecu_state *st, psr_real a, psr_real s, psr_real rate,
                               psr_real force)
{
    psr_ecu_law_status *l = &st->law;
    const psr_real dt = st->dt;
    psr_real v, error, base, integral, u, w, total;
    if (!l->has_bias) {
        l->accel_bias = a;
        l->has_bias = 1;
    } else {
        l->accel_bias = st->keep_bias * l->accel_bias + (1 - st->keep_bias) * a;
    }
    v = st->leak_v * l->body_velocity + (a - l->accel_bias) * dt;
    l->body_velocity = v;
    error = -st->sky_damping * v - st->relative_damping * rate - force;
    base = st->force_gain * error + st->travel_rate_gain * rate + st->height_gain * s;
    integral = l->travel_integral + s * dt;
    u = skyhook_output(st, base, error, s, integral, &w, &total);
    if (!may_integrate(st, u, st->ki_h * s)) {
        integral = l->travel_integral;
        u = skyhook_output(st, base, error, s, integral, &w, &total);
    }
    if (st->has_ki_f && !may_integrate(st, u, st->ki_f * total)) {
        u -= st->ki_f * (w - l->force_integral);
        w = l->force_integral;
    }
    l->travel_integral = integral;
    l->force_integral = w;
    return clamp(st, u);
}

psr_real psr_ecu_law_update(psr_ecu_state *st, psr_real sprung_accel, psr_real suspension_travel,
                            psr_real travel_rate, psr_real actuator_force)
{
    switch (st->gains.law) {
    case PSR_ECU_LAW_PI_RIDE_HEIGHT:
        return ride_height_update(st, sprung_accel, suspension_travel);
    case PSR_ECU_LAW_SKYHOOK:
        return skyhook_update(st, sprung_accel, suspension_travel, travel_rate, actuator_force);
    default:
        return pi_update(st, sprung_accel);
    }
}

/* ControlLaw.reset and each law's own: every control state to rest; the skyhook's
   bias estimate is the sensor's, so it stays */
void psr_ecu_law_reset(psr_ecu_state *st)
{
    psr_ecu_law_status *l = &st->law;
    l->output = 0;
    l->saturated = 0;
    l->limited = 0;
    st->held_flag = 0;
    l->accel_integral = 0;
    l->travel_integral = 0;
    l->body_velocity = 0;
    l->force_integral = 0;
    l->has_last_error = 0;
    l->last_error = 0;
}

void psr_ecu_get_law_status(const psr_ecu_state *st, psr_ecu_law_status *out)
{
    if (st != NULL && out != NULL) {
        *out = st->law;
    }
}
