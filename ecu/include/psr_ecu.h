/*
 * psr_ecu: the suspension controller as portable C99 -- the valve-voltage laws,
 * their limits and anti-windup, the input sample gate and the staleness
 * watchdog with its 0 V fail-safe -- for an ECU, a native node or a test.
 *
 * It is the C twin of the Python core and equals it to the last bit in
 * double (test/test_ecu_law.py drives both sample by sample):
 *   laws        pneumatic_suspension_ros/model/laws.py, model/controller.py
 *   gate        model/safety.py SampleGate (+ failsafe_stamp_ns)
 *   watchdog    loop/watchdog.py StalenessWatchdog
 *   per sample  loop/controller_step.py ControllerStep (what pi_controller runs)
 * The arithmetic is written in the Python order; build with
 * -ffp-contract=off so that no multiply-add is fused.
 *
 * Rules of the library: the caller owns the state (no heap), no mutable
 * globals, no I/O, no ROS. psr_ecu_init and psr_ecu_set_gains may call libm
 * (exp of the leak times, the ns tick); psr_ecu_step, psr_ecu_poll and every
 * other per-tick function use + - * / and compares only, in psr_real.
 *
 * The per-tick functions do not check their pointers (init and set_gains do);
 * stamps and clocks are assumed within +-2^62 ns, where no difference overflows.
 *
 * Number type: psr_real is double unless built with -DPSR_ECU_REAL=float
 * (single-precision FPUs). Parameters are always given and validated in
 * double (they come from a YAML file; the ranges are those of the Python
 * core), then stored as psr_real. Stamps and clocks are int64 nanoseconds.
 *
 * Timing contract (docs/ECU.md): step answers sample k with a command
 * stamped k. With an actuation delay d = 1 the caller applies it from tick
 * k + 1; with d = 0 within tick k. The library itself holds no delay line.
 */
#ifndef PSR_ECU_H
#define PSR_ECU_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#ifndef PSR_ECU_REAL
#define PSR_ECU_REAL double
#endif
/** The number type of every per-tick computation. */
typedef PSR_ECU_REAL psr_real;

/* -- parameters ------------------------------------------------------------- */

/** controller.law: which equations run (model/laws.py LAWS). */
typedef enum {
    PSR_ECU_LAW_PI = 0,          /* "pi": PI(D) on sprung acceleration */
    PSR_ECU_LAW_PI_RIDE_HEIGHT,  /* "pi_ride_height": pi + slow PI on travel */
    PSR_ECU_LAW_SKYHOOK,         /* "skyhook": force loop on a skyhook target */
    PSR_ECU_LAW_COUNT
} psr_ecu_law;

/**
 * The controller.* parameters, in model.params.ControllerParams' field order
 * and units; ranges as there (inclusive unless "(": open). +-INFINITY is
 * allowed where the range reaches it (Ti, height_Ti, accel_bias_time,
 * force_Ti, force_leak: inf disables the term; u_min, u_max: no limit).
 */
typedef struct {
    psr_ecu_law law;
    double kp;               /* [0, 1e9] V/(m/s^2) */
    double Ti;               /* (0, inf] s */
    double Td;               /* [0, 1e3] s */
    double a_ref;            /* [-1e3, 1e3] m/s^2 */
    double u_min;            /* [-inf, 0] V, below u_max */
    double u_max;            /* [0, inf] V */
    double anti_windup;      /* [0, 1]; >= 0.5: conditional integration */
    double height_gain;      /* [-1e6, 1e6] V/m */
    double height_Ti;        /* (0, inf] s */
    double sky_damping;      /* [0, 1e7] N*s/m */
    double velocity_leak;    /* (0, 1e4] s */
    double accel_bias_time;  /* (0, inf] s */
    double force_gain;       /* [0, 1] V/N */
    double travel_rate_gain; /* [-1e4, 1e4] V/(m/s) */
    double relative_damping; /* [-1e7, 1e7] N*s/m */
    double force_Ti;         /* (0, inf] s */
    double force_leak;       /* (0, inf] s */
} psr_ecu_gains;

/**
 * Everything init needs: the gains, the tick and pi_controller's input
 * guard parameters (same names and ranges as its ROS parameters).
 */
typedef struct {
    psr_ecu_gains gains;
    double dt;               /* [1e-5, 0.1] s: the run's dt; dt_ns = round(dt * 1e9) */
    double max_abs_accel;    /* [1e-3, 1e6] m/s^2: |sprung_accel| beyond is refused */
    int64_t stale_ticks;     /* [1, 1e6]: stale after stale_ticks * dt_ns without a good sample */
    double failsafe_period;  /* [1e-3, 60] s: while stale, repeat 0 V this often */
    int judged;              /* 1: staleness judged (realtime, or lockstep integrated);
                                0: never stale, no fail-safe (a lockstep plant that is
                                not integrated does not wait for the controller) */
} psr_ecu_params;

/**
 * Result of a validation: PSR_ECU_OK or the parameter that is bad (the
 * first one in field order, as the Python ParameterError names it).
 * psr_ecu_status_param() gives its name, psr_ecu_status_range() its range.
 */
typedef enum {
    PSR_ECU_OK = 0,
    PSR_ECU_BAD_LAW,              /* not a psr_ecu_law */
    PSR_ECU_BAD_KP,
    PSR_ECU_BAD_TI,
    PSR_ECU_BAD_TD,
    PSR_ECU_BAD_A_REF,
    PSR_ECU_BAD_U_MIN,
    PSR_ECU_BAD_U_MAX,
    PSR_ECU_BAD_ANTI_WINDUP,
    PSR_ECU_BAD_HEIGHT_GAIN,
    PSR_ECU_BAD_HEIGHT_TI,
    PSR_ECU_BAD_SKY_DAMPING,
    PSR_ECU_BAD_VELOCITY_LEAK,
    PSR_ECU_BAD_ACCEL_BIAS_TIME,
    PSR_ECU_BAD_FORCE_GAIN,
    PSR_ECU_BAD_TRAVEL_RATE_GAIN,
    PSR_ECU_BAD_RELATIVE_DAMPING,
    PSR_ECU_BAD_FORCE_TI,
    PSR_ECU_BAD_FORCE_LEAK,
    PSR_ECU_BAD_U_ORDER,          /* u_min >= u_max (both in range) */
    PSR_ECU_BAD_LAW_CHANGE,       /* set_gains: the law cannot change in flight */
    PSR_ECU_BAD_DT,
    PSR_ECU_BAD_MAX_ABS_ACCEL,
    PSR_ECU_BAD_STALE_TICKS,
    PSR_ECU_BAD_FAILSAFE_PERIOD,
    PSR_ECU_BAD_NULL,             /* a NULL pointer argument */
    PSR_ECU_STATUS_COUNT
} psr_ecu_status;

/** Why a value was refused (for the caller's one-line message). */
typedef enum {
    PSR_ECU_REASON_NONE = 0,
    PSR_ECU_REASON_NOT_FINITE,    /* NaN, or an infinity the range does not reach:
                                     "<name>: <value> is not a finite number" */
    PSR_ECU_REASON_OUTSIDE,       /* "<name>: <value> is outside <range>" */
    PSR_ECU_REASON_NOT_BELOW,     /* "controller.u_min: <u_min> must be below u_max <u_max>" */
    PSR_ECU_REASON_NOT_ONE_OF,    /* law: "<name>: <value> is not one of pi, pi_ride_height, skyhook" */
    PSR_ECU_REASON_IN_FLIGHT,     /* "controller.law: <value> cannot change in flight" */
    PSR_ECU_REASON_NULL
} psr_ecu_reason;

/** A refusal in full: which parameter, why, and the value refused. */
typedef struct {
    psr_ecu_status status;
    psr_ecu_reason reason;
    double value;                 /* the refused value (the law as a number for law) */
} psr_ecu_error;

/** ControllerParams() defaults (law pi, kp 0, ...). */
void psr_ecu_gains_default(psr_ecu_gains *g);
/** Gain defaults plus pi_controller's parameter defaults, dt 1 ms, judged. */
void psr_ecu_params_default(psr_ecu_params *p);

/** Validate gains as ControllerParams does; err (may be NULL) says why. */
psr_ecu_status psr_ecu_check_gains(const psr_ecu_gains *g, psr_ecu_error *err);
/** Validate everything init takes: the gains first, then dt and the guard. */
psr_ecu_status psr_ecu_check_params(const psr_ecu_params *p, psr_ecu_error *err);

/** "controller.kp", "dt", "max_abs_accel", ...; "" for PSR_ECU_OK. */
const char *psr_ecu_status_param(psr_ecu_status s);
/** The range as the Python core writes it: "[0, 1e+09] V/(m/s^2)", "(0, inf] s"; "" if none. */
const char *psr_ecu_status_range(psr_ecu_status s);
/** "pi", "pi_ride_height", "skyhook"; NULL if not a law. */
const char *psr_ecu_law_name(psr_ecu_law law);
/** The law a name means; PSR_ECU_BAD_LAW if none. */
psr_ecu_status psr_ecu_law_parse(const char *name, psr_ecu_law *law);
/** 1 if the law reads suspension travel, travel rate or actuator force
    (the node must then pair actuator_state with sprung_accel). */
int psr_ecu_law_needs_actuator_state(psr_ecu_law law);

/* -- one sample, one command -------------------------------------------------- */

/** One reading: sprung_accel sample k and, for laws that need it, actuator_state k. */
typedef struct {
    int64_t stamp_ns;             /* the sprung_accel sample's header stamp */
    psr_real sprung_accel;        /* m/s^2, up positive */
    psr_real suspension_travel;   /* m, z2 - z1 (actuator_state position[0]) */
    psr_real travel_rate;         /* m/s (actuator_state velocity[0]) */
    psr_real actuator_force;      /* N (actuator_state effort[0]) */
    int has_actuator;             /* 0: no actuator_state paired with it; a law that
                                     needs one then judges the reading as non-finite */
} psr_ecu_sample;

/** What the gate made of a sample (model.safety.Verdict, without JUMP:
    the controller's gate has no jump limit). */
typedef enum {
    PSR_ECU_ACCEPTED = 0,
    PSR_ECU_RESUMED,              /* accepted, and the first after a gap (or ever) */
    PSR_ECU_NON_FINITE,
    PSR_ECU_OUT_OF_RANGE,
    PSR_ECU_DUPLICATE,
    PSR_ECU_OUT_OF_ORDER,
    PSR_ECU_VERDICT_COUNT
} psr_ecu_verdict;

/** "accepted", "resumed", "non_finite", "out_of_range", "duplicate", "out_of_order". */
const char *psr_ecu_verdict_name(psr_ecu_verdict v);

/** What the watchdog asked for (loop.watchdog.Action). */
typedef enum {
    PSR_ECU_ACTION_NONE = 0,
    PSR_ECU_ACTION_TRIP,          /* input stale: 0 V now, law reset, fail-safe on */
    PSR_ECU_ACTION_REPEAT         /* still stale: the periodic 0 V reminder */
} psr_ecu_action;

/**
 * What the caller must publish after step, judge or poll, in this order:
 * 1. if zero: a 0 V command stamped zero_stamp_ns (a fail-safe trip or
 *    repeat; its stamp is past the last sample's, so a consumer that keeps
 *    the newest command by stamp takes it);
 * 2. if answer: u stamped stamp_ns, the sample's own stamp.
 * A duplicate or older stamp gets no answer (never answered twice, never
 * out of order). A bad value (non-finite, out of range, no actuator_state)
 * is answered with the held output and never reaches the law.
 */
typedef struct {
    int zero;
    int64_t zero_stamp_ns;
    psr_ecu_action action;        /* why zero (NONE when zero is 0) */
    int answer;
    int64_t stamp_ns;
    psr_real u;                   /* V */
    psr_ecu_verdict verdict;      /* step only (poll: PSR_ECU_VERDICT_COUNT) */
    int resumed;                  /* the law was reset before this answer: first good
                                     sample after a gap (or ever) */
    int saturated;                /* the law's output was outside [u_min, u_max] */
} psr_ecu_command;

/** Totals for diagnostics; they only grow (pi_controller's /diagnostics values). */
typedef struct {
    uint64_t answered;            /* answers (not 0 V commands) */
    uint64_t held;                /* answers with the held output (bad value) */
    uint64_t saturated;           /* answers where the law saturated */
    uint64_t zero_commands;       /* 0 V fail-safe, repeat and final commands */
    uint64_t verdicts[PSR_ECU_VERDICT_COUNT]; /* the gate's count of each verdict */
    uint64_t gate_stale_events;   /* the gate's FRESH -> STALE transitions */
    uint64_t trips;               /* the watchdog's trips (pi_controller's stale_events) */
    uint64_t repeats;             /* the watchdog's 0 V repeats */
    uint64_t ignored;             /* readings the watchdog ignored (not newer) */
    uint64_t actuator_rejected;   /* actuator_state present but not finite */
} psr_ecu_counters;

/** The law's internal state, for diagnostics and tests. */
typedef struct {
    psr_real output;              /* the last output (the held answer), V */
    int saturated;                /* last update: output outside the limits */
    int limited;                  /* last update: clipped or an integrator held */
    psr_real accel_integral;      /* pi, pi_ride_height: sum e dt */
    psr_real travel_integral;     /* pi_ride_height, skyhook: sum s dt */
    psr_real body_velocity;       /* skyhook: leaky velocity estimate */
    psr_real force_integral;      /* skyhook: W_F */
    psr_real accel_bias;          /* skyhook: bias estimate (kept over resets) */
    int has_bias;                 /* skyhook: the bias was read (first sample) */
    int has_last_error;           /* pi, pi_ride_height: a last error exists */
    psr_real last_error;
} psr_ecu_law_status;

/* -- the state (caller-owned; read it only through the functions below) -------- */

typedef struct {
    /* gains as psr_real, and the constants init derives from them */
    psr_ecu_gains gains;          /* as validated (double) */
    psr_real dt, kp, Td, a_ref, u_min, u_max, anti_windup, height_gain;
    psr_real sky_damping, force_gain, travel_rate_gain, relative_damping;
    psr_real inv_ti, inv_height_ti, ki_f, ki_h, keep_bias, leak_v, leak_f;
    int aw_on;                    /* anti_windup >= 0.5 */
    int has_ki_f;                 /* ki_f != 0: the force integral exists */
    /* law state */
    psr_ecu_law_status law;
    int held_flag;                /* an integrator was held this update */
    /* gate (model.safety.SampleGate) */
    int gate_state;               /* 0 waiting, 1 fresh, 2 stale */
    psr_real max_abs_accel;
    int has_gate_stamp;
    int64_t gate_last_stamp_ns;
    int64_t gate_last_accept_ns;
    /* watchdog (loop.watchdog.StalenessWatchdog) */
    int judged;
    int wd_state;                 /* 0 waiting, 1 fresh, 2 tripped */
    int64_t dt_ns, stale_after_ns, repeat_period_ns;
    int64_t wd_last_feed_ns, wd_last_stamp_ns, wd_next_repeat_ns, wd_tripped_at_ns;
    int has_wd_stamp;
    /* node */
    int failsafe;                 /* output forced to 0 V: the input is stale */
    psr_ecu_counters counters;
} psr_ecu_state;

/** sizeof(psr_ecu_state), for callers that cannot see the struct (ctypes). */
size_t psr_ecu_state_size(void);

/** Validate p and start from rest (fresh law, gate and watchdog waiting).
    On an error st is left as it was. May use libm. */
psr_ecu_status psr_ecu_init(psr_ecu_state *st, const psr_ecu_params *p, psr_ecu_error *err);

/** Change the gains while running (law.set_gains): validated first, the law
    may not change; the integrals and the bias estimate are kept (bumpless).
    On an error nothing changes. May use libm. */
psr_ecu_status psr_ecu_set_gains(psr_ecu_state *st, const psr_ecu_gains *g, psr_ecu_error *err);

/**
 * One sample received at now_ns on the staleness clock (realtime: the
 * steady clock at receipt; lockstep: the sample's own stamp). Judges it,
 * feeds the watchdog, runs the law or holds, and says what to publish.
 * A bad value also polls the watchdog at now_ns (it may trip or repeat).
 */
void psr_ecu_step(psr_ecu_state *st, const psr_ecu_sample *s, int64_t now_ns,
                  psr_ecu_command *cmd);

/**
 * As psr_ecu_step, but the law is not run: the sample is judged, feeds the
 * watchdog (a resume still resets the law and ends the fail-safe; a bad value
 * still polls) and is answered with the law's held output, which the caller
 * replaces by 0 V. For a node that is not engaged (lifecycle inactive): the
 * fail-safe keeps watching, and activate (psr_ecu_law_reset) starts from a law
 * that saw no sample, the skyhook's bias estimate included -- as pi_controller
 * (loop/controller_step.py offer(drives=False)). cmd->saturated is 0.
 */
void psr_ecu_judge(psr_ecu_state *st, const psr_ecu_sample *s, int64_t now_ns,
                   psr_ecu_command *cmd);

/** Whenever the caller wakes without a sample: may trip (0 V, law reset) or
    repeat the 0 V. cmd->answer is always 0. */
void psr_ecu_poll(psr_ecu_state *st, int64_t now_ns, psr_ecu_command *cmd);

/** The earliest time a poll can do something; 0 if only a sample can
    (waiting, or not judged). Sleep at most until then to trip on time. */
int psr_ecu_next_deadline_ns(const psr_ecu_state *st, int64_t *deadline_ns);

/** Shutdown: fail-safe on; returns the stamp of the final 0 V command to publish. */
int64_t psr_ecu_shutdown(psr_ecu_state *st, int64_t now_ns);

/** Time since the last good sample on the staleness clock; 0 if none yet. */
int psr_ecu_input_age_ns(const psr_ecu_state *st, int64_t now_ns, int64_t *age_ns);

/** The stamp of the last reading the watchdog was fed (pi_controller's fail-safe
    log line: "stamp <ns> ns"); 0 if none (nothing fed yet, or not judged). */
int psr_ecu_last_stamp_ns(const psr_ecu_state *st, int64_t *stamp_ns);

/** 1 while the output is forced to 0 V (stale input, or after shutdown). */
int psr_ecu_failsafe(const psr_ecu_state *st);

void psr_ecu_get_counters(const psr_ecu_state *st, psr_ecu_counters *out);
void psr_ecu_get_law_status(const psr_ecu_state *st, psr_ecu_law_status *out);
/** The gains in force (as validated, double). */
void psr_ecu_get_gains(const psr_ecu_state *st, psr_ecu_gains *out);

/* -- the law alone (no gate, no watchdog): for callers that judge inputs
      themselves, and for tests. Inputs must be finite. ------------------- */

/** One law update (ControlLaw.update): the clamped valve voltage. */
psr_real psr_ecu_law_update(psr_ecu_state *st, psr_real sprung_accel, psr_real suspension_travel,
                            psr_real travel_rate, psr_real actuator_force);
/** ControlLaw.reset: forget the control states (the skyhook bias stays). */
void psr_ecu_law_reset(psr_ecu_state *st);

#ifdef __cplusplus
}
#endif

#endif /* PSR_ECU_H */
