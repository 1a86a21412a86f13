/*
 * ecu_controller as a managed node: the valve's side of the lifecycle (managed.c, the
 * twin of loop/managed.py ValveStates: no rcl inside) and rcl_lifecycle's standard
 * machine with its services served from the node's own wait set (lifecycle.c).
 * docs/NODES.md "Lifecycle (managed nodes)" is the contract, docs/ECU.md "Lifecycle"
 * how it maps onto micro-ROS's rclc_lifecycle.
 */
#ifndef ECU_LIFECYCLE_H
#define ECU_LIFECYCLE_H

#include <stddef.h>
#include <stdint.h>

#include <rcl/rcl.h>
#include <rcl_lifecycle/rcl_lifecycle.h>

/* -- the valve in each state (loop/managed.py) ---------------------------------------- */

typedef enum {
    ECU_UNCONFIGURED = 0,
    ECU_INACTIVE,
    ECU_ACTIVE,
    ECU_FINALIZED
} ecu_primary_state;

/** What a state lets the valve be told, and when a held 0 V is due (time passed in). */
typedef struct {
    ecu_primary_state state;
    int64_t dt_ns, hold_period_ns;
    uint64_t activations;
    uint64_t zero_answers;    /* samples answered 0 V because not active */
    uint64_t held_zeros;      /* 0 V commands repeated without samples */
    int has_last;             /* a command went out since configure */
    int64_t last_stamp_ns;    /* the newest command's stamp (answer or 0 V) */
    int64_t last_sent_ns;     /* when a command last went out */
} ecu_valve_states;

/** A 0 V that answers no sample: publish it now with this stamp (zero 0: nothing). */
typedef struct {
    int zero;
    int64_t stamp_ns;
} ecu_zero;

void ecu_valve_init(ecu_valve_states *v, int64_t dt_ns, int64_t hold_period_ns);
const char *ecu_valve_state_name(const ecu_valve_states *v);
int ecu_valve_configured(const ecu_valve_states *v);
int ecu_valve_drives(const ecu_valve_states *v);
void ecu_valve_configure(ecu_valve_states *v);
void ecu_valve_cleanup(ecu_valve_states *v);
void ecu_valve_activate(ecu_valve_states *v);
ecu_zero ecu_valve_deactivate(ecu_valve_states *v, int64_t now_ns);
ecu_zero ecu_valve_shutdown(ecu_valve_states *v, int64_t now_ns);
/** An error (while active, or in a transition): the fail-safe 0 V if configured; unconfigured. */
ecu_zero ecu_valve_error(ecu_valve_states *v, int64_t now_ns);
/** The voltage answering the sample stamped stamp_ns: law_u when active, else 0 V (counted). */
double ecu_valve_answer(ecu_valve_states *v, int64_t stamp_ns, double law_u, int64_t now_ns);
/** Inactive and no command for hold_period: the held 0 V to repeat. */
ecu_zero ecu_valve_poll(ecu_valve_states *v, int64_t now_ns);
/** When poll may next send; 0 if it cannot (not inactive, nothing sent yet). */
int ecu_valve_next_deadline_ns(const ecu_valve_states *v, int64_t *deadline_ns);
/** model.safety.failsafe_stamp_ns: one tick on at least, on the source's time base. */
int64_t ecu_failsafe_stamp_ns(int has_last, int64_t last_stamp_ns, int64_t elapsed_ns,
                              int64_t dt_ns);

/* -- rcl_lifecycle's machine and services (lifecycle.c) ------------------------------- */

/** A transition callback's answer (lifecycle_msgs' callback results). */
typedef enum { ECU_LC_SUCCESS = 0, ECU_LC_FAILURE, ECU_LC_ERROR } ecu_lc_return;

typedef ecu_lc_return (*ecu_lc_callback)(void *user);

/** The node's transition callbacks; NULL: SUCCESS without doing anything. */
typedef struct {
    ecu_lc_callback on_configure, on_cleanup, on_activate, on_deactivate, on_shutdown, on_error;
    void *user;
} ecu_lc_callbacks;

/** The five lifecycle services in a wait set (change_state, get_state, get_available_states,
    get_available_transitions, get_transition_graph). */
#define ECU_LC_SERVICES 5

typedef struct {
    rcl_lifecycle_state_machine_t sm;
    rcl_node_t *node;
    ecu_lc_callbacks cb;
    int ready;
} ecu_lifecycle;

/** The standard machine with rcl's com interface (~/change_state, ..., ~/transition_event);
    0, or -1 with rcl's error left set. */
int ecu_lifecycle_init(ecu_lifecycle *lc, rcl_node_t *node, const rcl_allocator_t *alloc,
                       const ecu_lc_callbacks *cb);
void ecu_lifecycle_fini(ecu_lifecycle *lc);
void ecu_lifecycle_add_to_wait_set(ecu_lifecycle *lc, rcl_wait_set_t *ws);
/** Answer every pending lifecycle request (a change_state runs its callbacks here). */
void ecu_lifecycle_serve(ecu_lifecycle *lc);
/** Run a transition by label ("configure", ...; rcl's labels) as change_state would:
    1 when its callback succeeded, 0 when refused, failed or errored. */
int ecu_lifecycle_change(ecu_lifecycle *lc, const char *label);
/** The current state's label: unconfigured, inactive, active, finalized, or a
    transition state's (configuring, ...). */
const char *ecu_lifecycle_state_label(const ecu_lifecycle *lc);

#endif /* ECU_LIFECYCLE_H */
