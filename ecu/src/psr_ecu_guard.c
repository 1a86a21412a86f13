/*
 * What pi_controller does with each sample and each wake-up, without ROS:
 * model.safety.SampleGate (values and stamp order), loop.watchdog's
 * StalenessWatchdog (when to go to 0 V, how often to repeat it, when control
 * resumes) and loop/controller_step.py's ControllerStep around the law (what
 * pi_controller runs per sample and per wake-up). Per-tick code: no library call (isfinite is a macro).
 */
#include <math.h>

#include "psr_ecu.h"
#include "psr_ecu_internal.h"

static void clear(psr_ecu_command *cmd, psr_ecu_verdict verdict)
{
    cmd->zero = 0;
    cmd->zero_stamp_ns = 0;
    cmd->action = PSR_ECU_ACTION_NONE;
    cmd->answer = 0;
    cmd->stamp_ns = 0;
    cmd->u = 0;
    cmd->verdict = verdict;
    cmd->resumed = 0;
    cmd->saturated = 0;
}

/* -- gate ------------------------------------------------------------------- */

/* SampleGate.check: FRESH -> STALE once no sample was accepted for longer than the
   timeout (never when staleness is not judged) */
static void gate_check(psr_ecu_state *st, int64_t now_ns)
{
    if (st->judged && st->gate_state == PSR_ECU_FRESH
            && now_ns - st->gate_last_accept_ns > st->stale_after_ns) {
        st->gate_state = PSR_ECU_STALE;
        st->counters.gate_stale_events++;
    }
}

/* SampleGate._judge: stamp order only while fresh (after a gap any stamp resumes) */
static psr_ecu_verdict gate_judge(const psr_ecu_state *st, int bad, psr_real value,
                                  int64_t stamp_ns)
{
    const int fresh = st->gate_state == PSR_ECU_FRESH;
    if (fresh && st->has_gate_stamp) {
        if (stamp_ns == st->gate_last_stamp_ns) {
            return PSR_ECU_DUPLICATE;
        }
        if (stamp_ns < st->gate_last_stamp_ns) {
            return PSR_ECU_OUT_OF_ORDER;
        }
    }
    if (bad || !isfinite(value)) {
        return PSR_ECU_NON_FINITE;
    }
    if (!(-st->max_abs_accel <= value && value <= st->max_abs_accel)) {
        return PSR_ECU_OUT_OF_RANGE;
    }
    return fresh ? PSR_ECU_ACCEPTED : PSR_ECU_RESUMED;
}

/* SampleGate.offer: a value refused still uses up its stamp (each stamp is answered
   at most once) but refreshes nothing */
static psr_ecu_verdict gate_offer(psr_ecu_state *st, int bad, psr_real value, int64_t stamp_ns,
                                  int64_t at_ns)
{
    psr_ecu_verdict v;
    gate_check(st, at_ns);
    v = gate_judge(st, bad, value, stamp_ns);
    st->counters.verdicts[v]++;
    if (v != PSR_ECU_DUPLICATE && v != PSR_ECU_OUT_OF_ORDER) {
        st->gate_last_stamp_ns = stamp_ns;
        st->has_gate_stamp = 1;
    }
    if (v == PSR_ECU_ACCEPTED || v == PSR_ECU_RESUMED) {
        st->gate_state = PSR_ECU_FRESH;
        st->gate_last_accept_ns = at_ns;
    }
    return v;
}

/* -- watchdog ----------------------------------------------------------------- */

static int wd_overdue(const psr_ecu_state *st, int64_t now_ns)
{
    return st->wd_state != PSR_ECU_WAITING && now_ns - st->wd_last_feed_ns > st->stale_after_ns;
}

static void wd_trip(psr_ecu_state *st, int64_t now_ns)
{
    st->wd_state = PSR_ECU_STALE;
    st->counters.trips++;
    st->wd_tripped_at_ns = now_ns;
    st->wd_next_repeat_ns = now_ns + st->repeat_period_ns;
}

/* StalenessWatchdog.feed: 1 if the reading resumed control (first after a trip or
   ever), 0 if fed, -1 if ignored (not newer while fresh) */
static int wd_feed(psr_ecu_state *st, int64_t stamp_ns, int64_t now_ns)
{
    int resumed;
    if (st->wd_state == PSR_ECU_FRESH && st->has_wd_stamp && stamp_ns <= st->wd_last_stamp_ns) {
        st->counters.ignored++;
        return -1;
    }
    if (st->wd_state == PSR_ECU_FRESH && wd_overdue(st, now_ns)) {
        wd_trip(st, now_ns);  /* a gap nobody polled for still counts */
    }
    resumed = st->wd_state != PSR_ECU_FRESH;
    st->wd_state = PSR_ECU_FRESH;
    st->wd_last_feed_ns = now_ns;
    st->wd_last_stamp_ns = stamp_ns;
    st->has_wd_stamp = 1;
    return resumed;
}

/* StalenessWatchdog.poll */
static psr_ecu_action wd_poll(psr_ecu_state *st, int64_t now_ns)
{
    if (st->wd_state == PSR_ECU_FRESH) {
        if (wd_overdue(st, now_ns)) {
            wd_trip(st, now_ns);
            return PSR_ECU_ACTION_TRIP;
        }
        return PSR_ECU_ACTION_NONE;
    }
    if (st->wd_state == PSR_ECU_STALE && now_ns >= st->wd_next_repeat_ns) {
        st->counters.repeats++;
        /* the next reminder a period after this one, however late this one was */
        st->wd_next_repeat_ns = now_ns + st->repeat_period_ns;
        return PSR_ECU_ACTION_REPEAT;
    }
    return PSR_ECU_ACTION_NONE;
}

/* -- the node's fail-safe --------------------------------------------------------- */

/* failsafe_stamp_ns on the gate's last stamp: at least one tick past it, or where the
   source should be by now */
static int64_t zero_stamp(psr_ecu_state *st, int64_t now_ns)
{
    int64_t elapsed = 0, ticks;
    const int64_t base = st->has_gate_stamp ? st->gate_last_stamp_ns : -st->dt_ns;
    if (st->judged && st->wd_state != PSR_ECU_WAITING) {
        elapsed = now_ns - st->wd_last_feed_ns;
        if (elapsed < 0) {
            elapsed = 0;
        }
    }
    ticks = elapsed / st->dt_ns;
    if (ticks < 1) {
        ticks = 1;
    }
    st->counters.zero_commands++;
    return base + ticks * st->dt_ns;
}

/* _watch: a trip is 0 V, a reset law and the fail-safe flag; a repeat is 0 V again */
static void watch(psr_ecu_state *st, int64_t now_ns, psr_ecu_command *cmd)
{
    psr_ecu_action action;
    if (!st->judged) {
        return;
    }
    action = wd_poll(st, now_ns);
    if (action == PSR_ECU_ACTION_TRIP) {
        st->failsafe = 1;
        psr_ecu_law_reset(st);
    }
    if (action != PSR_ECU_ACTION_NONE) {
        cmd->zero = 1;
        cmd->zero_stamp_ns = zero_stamp(st, now_ns);
        cmd->action = action;
    }
}

/* ControllerStep.offer: step (drives) or judge (the law not run) */
static void offer(psr_ecu_state *st, const psr_ecu_sample *s, int64_t now_ns,
                  psr_ecu_command *cmd, int drives)
{
    int bad_actuator = 0;
    psr_ecu_verdict v;
    clear(cmd, PSR_ECU_VERDICT_COUNT);
    if (psr_ecu_law_needs_actuator_state(st->gains.law)) {
        if (!s->has_actuator) {
            bad_actuator = 1;  /* no reading paired with it (the node counts it unpaired) */
        } else if (!isfinite(s->suspension_travel) || !isfinite(s->travel_rate)
                   || !isfinite(s->actuator_force)) {
            bad_actuator = 1;  /* the reading is bad as a whole: judged as non-finite */
            st->counters.actuator_rejected++;
        }
    }
    v = gate_offer(st, bad_actuator, s->sprung_accel, s->stamp_ns, now_ns);
    cmd->verdict = v;
    if (v == PSR_ECU_DUPLICATE || v == PSR_ECU_OUT_OF_ORDER) {
        return;  /* never answered twice, never out of order */
    }
    if (v == PSR_ECU_ACCEPTED || v == PSR_ECU_RESUMED) {
        const int resumed = st->judged ? wd_feed(st, s->stamp_ns, now_ns) == 1
                                       : v == PSR_ECU_RESUMED;
        if (resumed) {  /* first good sample after a gap (or ever): from a reset law */
            psr_ecu_law_reset(st);
            st->failsafe = 0;
            cmd->resumed = 1;
        }
        if (drives) {
            cmd->u = psr_ecu_law_update(st, s->sprung_accel, s->suspension_travel,
                                        s->travel_rate, s->actuator_force);
            cmd->saturated = st->law.saturated;
            if (st->law.saturated) {
                st->counters.saturated++;
            }
        } else {  /* not engaged: judged and fed, the law left as it is */
            cmd->u = st->law.output;
        }
    } else {  /* a bad value: the held output, never used; it feeds nothing */
        watch(st, now_ns, cmd);
        st->counters.held++;
        cmd->u = st->law.output;
    }
    cmd->answer = 1;
    cmd->stamp_ns = s->stamp_ns;  /* the sample's own stamp */
    st->counters.answered++;
}

void psr_ecu_step(psr_ecu_state *st, const psr_ecu_sample *s, int64_t now_ns,
                  psr_ecu_command *cmd)
{
    offer(st, s, now_ns, cmd, 1);
}

void psr_ecu_judge(psr_ecu_state *st, const psr_ecu_sample *s, int64_t now_ns,
                   psr_ecu_command *cmd)
{
    offer(st, s, now_ns, cmd, 0);
}

void psr_ecu_poll(psr_ecu_state *st, int64_t now_ns, psr_ecu_command *cmd)
{
    clear(cmd, PSR_ECU_VERDICT_COUNT);
    watch(st, now_ns, cmd);
}

int psr_ecu_next_deadline_ns(const psr_ecu_state *st, int64_t *deadline_ns)
{
    if (!st->judged || st->wd_state == PSR_ECU_WAITING) {
        return 0;
    }
    *deadline_ns = st->wd_state == PSR_ECU_FRESH
        ? st->wd_last_feed_ns + st->stale_after_ns + 1 : st->wd_next_repeat_ns;
    return 1;
}

int64_t psr_ecu_shutdown(psr_ecu_state *st, int64_t now_ns)
{
    st->failsafe = 1;
    return zero_stamp(st, now_ns);
}

int psr_ecu_input_age_ns(const psr_ecu_state *st, int64_t now_ns, int64_t *age_ns)
{
    if (st->judged) {
        if (st->wd_state == PSR_ECU_WAITING) {
            return 0;
        }
        *age_ns = now_ns - st->wd_last_feed_ns;
        return 1;
    }
    if (st->gate_state == PSR_ECU_WAITING) {
        return 0;
    }
    *age_ns = now_ns - st->gate_last_accept_ns;
    return 1;
}

int psr_ecu_last_stamp_ns(const psr_ecu_state *st, int64_t *stamp_ns)
{
    if (!st->judged || !st->has_wd_stamp) {
        return 0;
    }
    *stamp_ns = st->wd_last_stamp_ns;
    return 1;
}

int psr_ecu_failsafe(const psr_ecu_state *st)
{
    return st->failsafe;
}

void psr_ecu_get_counters(const psr_ecu_state *st, psr_ecu_counters *out)
{
    if (st != NULL && out != NULL) {
        *out = st->counters;
    }
}
