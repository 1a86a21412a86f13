/*
 * rcl_lifecycle's standard machine served from the node's own rcl wait set.
 *
 * Why rcl_lifecycle with its com interface: the services (<node>/change_state,
 * get_state, get_available_states, get_available_transitions, get_transition_graph)
 * and the <node>/transition_event topic are the ones rclpy's and rclcpp's managed
 * nodes offer, so `ros2 lifecycle`, a lifecycle manager or nodes/lifecycle_client.py
 * drive this node unchanged. rcl_lifecycle creates them; it does not serve them (that
 * is the client library's part: rclcpp's LifecycleNode, rclpy's mixin). Here the node's
 * wait set wakes on them and ecu_lifecycle_serve answers, as rclcpp does: trigger the
 * transition (into its transition state), run the node's callback, trigger its result
 * (transition_success / _failure / _error), and on an error run error processing.
 * micro-ROS's rclc_lifecycle wraps the same rcl_lifecycle calls around its callbacks;
 * docs/ECU.md "Lifecycle" says how this maps onto it.
 */
#include <string.h>

#include <rcl/error_handling.h>
#include <rcutils/logging_macros.h>
#include <rosidl_runtime_c/string_functions.h>

#include <lifecycle_msgs/msg/state.h>
#include <lifecycle_msgs/msg/transition.h>
#include <lifecycle_msgs/msg/transition_description.h>
#include <lifecycle_msgs/msg/transition_event.h>
#include <lifecycle_msgs/srv/change_state.h>
#include <lifecycle_msgs/srv/get_available_states.h>
#include <lifecycle_msgs/srv/get_available_transitions.h>
#include <lifecycle_msgs/srv/get_state.h>

#include "lifecycle.h"

int ecu_lifecycle_init(ecu_lifecycle *lc, rcl_node_t *node, const rcl_allocator_t *alloc,
                       const ecu_lc_callbacks *cb) {
    rcl_lifecycle_state_machine_options_t opts = rcl_lifecycle_get_default_state_machine_options();
    memset(lc, 0, sizeof *lc);
    lc->sm = rcl_lifecycle_get_zero_initialized_state_machine();
    lc->node = node;
    lc->cb = *cb;
    opts.enable_com_interface = true;
    opts.initialize_default_states = true;
    opts.allocator = *alloc;
    if (rcl_lifecycle_state_machine_init(
            &lc->sm, node, ROSIDL_GET_MSG_TYPE_SUPPORT(lifecycle_msgs, msg, TransitionEvent),
            ROSIDL_GET_SRV_TYPE_SUPPORT(lifecycle_msgs, srv, ChangeState),
            ROSIDL_GET_SRV_TYPE_SUPPORT(lifecycle_msgs, srv, GetState),
            ROSIDL_GET_SRV_TYPE_SUPPORT(lifecycle_msgs, srv, GetAvailableStates),
            ROSIDL_GET_SRV_TYPE_SUPPORT(lifecycle_msgs, srv, GetAvailableTransitions),
            ROSIDL_GET_SRV_TYPE_SUPPORT(lifecycle_msgs, srv, GetAvailableTransitions),
            &opts) != RCL_RET_OK) {
        return -1;
    }
    lc->ready = 1;
    return 0;
}

void ecu_lifecycle_fini(ecu_lifecycle *lc) {
    if (lc->ready && rcl_lifecycle_state_machine_fini(&lc->sm, lc->node) != RCL_RET_OK) {
        rcl_reset_error();
    }
    lc->ready = 0;
}

const char *ecu_lifecycle_state_label(const ecu_lifecycle *lc) {
    return lc->ready && lc->sm.current_state != NULL ? lc->sm.current_state->label : "finalized";
}

static const rcl_service_t *service(const ecu_lifecycle *lc, int k) {
    const rcl_lifecycle_com_interface_t *c = &lc->sm.com_interface;
    const rcl_service_t *const all[ECU_LC_SERVICES] = {
        &c->srv_change_state, &c->srv_get_state, &c->srv_get_available_states,
        &c->srv_get_available_transitions, &c->srv_get_transition_graph};
    return all[k];
}

void ecu_lifecycle_add_to_wait_set(ecu_lifecycle *lc, rcl_wait_set_t *ws) {
    int k;
    if (!lc->ready) {
        return;
    }
    for (k = 0; k < ECU_LC_SERVICES; k++) {
        if (rcl_wait_set_add_service(ws, service(lc, k), NULL) != RCL_RET_OK) {
            rcl_reset_error();
        }
    }
}

/* the callback of the transition state the machine is in now */
static ecu_lc_callback callback_of(const ecu_lifecycle *lc, uint8_t state) {
    switch (state) {
    case lifecycle_msgs__msg__State__TRANSITION_STATE_CONFIGURING: return lc->cb.on_configure;
    case lifecycle_msgs__msg__State__TRANSITION_STATE_CLEANINGUP: return lc->cb.on_cleanup;
    case lifecycle_msgs__msg__State__TRANSITION_STATE_ACTIVATING: return lc->cb.on_activate;
    case lifecycle_msgs__msg__State__TRANSITION_STATE_DEACTIVATING: return lc->cb.on_deactivate;
    case lifecycle_msgs__msg__State__TRANSITION_STATE_SHUTTINGDOWN: return lc->cb.on_shutdown;
    case lifecycle_msgs__msg__State__TRANSITION_STATE_ERRORPROCESSING: return lc->cb.on_error;
    default: return NULL;
    }
}

static const char *result_label(ecu_lc_return r) {
    return r == ECU_LC_SUCCESS ? rcl_lifecycle_transition_success_label
        : r == ECU_LC_FAILURE ? rcl_lifecycle_transition_failure_label
                              : rcl_lifecycle_transition_error_label;
}

static ecu_lc_return run_callback(ecu_lifecycle *lc) {
    ecu_lc_callback f = callback_of(lc, lc->sm.current_state->id);
    return f != NULL ? f(lc->cb.user) : ECU_LC_SUCCESS;
}

static int finish(ecu_lifecycle *lc, ecu_lc_return r) {
    if (rcl_lifecycle_trigger_transition_by_label(&lc->sm, result_label(r), true) != RCL_RET_OK) {
        RCUTILS_LOG_ERROR_NAMED(rcl_node_get_logger_name(lc->node),
                                "lifecycle: %s after %s failed: %s", result_label(r),
                                lc->sm.current_state->label, rcl_get_error_string().str);
        rcl_reset_error();
        return -1;
    }
    return 0;
}

/* one transition of the current primary state: by label if given, else by id */
static int change(ecu_lifecycle *lc, const char *label, uint8_t id) {
    const rcl_lifecycle_transition_t *t;
    ecu_lc_return r;
    if (!lc->ready || lc->sm.current_state == NULL) {
        return 0;
    }
    t = label != NULL && label[0] ? rcl_lifecycle_get_transition_by_label(lc->sm.current_state, label)
                                  : rcl_lifecycle_get_transition_by_id(lc->sm.current_state, id);
    if (t == NULL) {
        rcl_reset_error();
        RCUTILS_LOG_WARN_NAMED(rcl_node_get_logger_name(lc->node),
                               "lifecycle: transition %s is not available in state %s",
                               label != NULL && label[0] ? label : "(by id)",
                               lc->sm.current_state->label);
        return 0;
    }
    if (rcl_lifecycle_trigger_transition_by_id(&lc->sm, (uint8_t)t->id, true) != RCL_RET_OK) {
        rcl_reset_error();
        return 0;
    }
    r = run_callback(lc);
    if (finish(lc, r) != 0) {
        return 0;
    }
    if (r == ECU_LC_ERROR && lc->sm.current_state->id
        == lifecycle_msgs__msg__State__TRANSITION_STATE_ERRORPROCESSING) {
        /* error processing: success ends in unconfigured, failure in finalized */
        ecu_lc_return e = run_callback(lc);
        (void)finish(lc, e == ECU_LC_SUCCESS ? ECU_LC_SUCCESS : ECU_LC_FAILURE);
    }
    return r == ECU_LC_SUCCESS;
}

int ecu_lifecycle_change(ecu_lifecycle *lc, const char *label) {
    return change(lc, label, 0);
}

static void set_state(lifecycle_msgs__msg__State *out, const rcl_lifecycle_state_t *s) {
    out->id = s->id;
    rosidl_runtime_c__String__assign(&out->label, s->label);
}

static void describe(lifecycle_msgs__msg__TransitionDescription *out,
                     const rcl_lifecycle_transition_t *t) {
    out->transition.id = (uint8_t)t->id;
    rosidl_runtime_c__String__assign(&out->transition.label, t->label);
    set_state(&out->start_state, t->start);
    set_state(&out->goal_state, t->goal);
}

static void serve_change_state(ecu_lifecycle *lc) {
    rcl_service_t *srv = &lc->sm.com_interface.srv_change_state;
    lifecycle_msgs__srv__ChangeState_Request req;
    lifecycle_msgs__srv__ChangeState_Response resp;
    rmw_request_id_t id;
    for (;;) {
        lifecycle_msgs__srv__ChangeState_Request__init(&req);
        if (rcl_take_request(srv, &id, &req) != RCL_RET_OK) {
            rcl_reset_error();
            lifecycle_msgs__srv__ChangeState_Request__fini(&req);
            return;
        }
        lifecycle_msgs__srv__ChangeState_Response__init(&resp);
        resp.success = change(lc, req.transition.label.data, req.transition.id) != 0;
        if (lc->ready && rcl_send_response(srv, &id, &resp) != RCL_RET_OK) {
            rcl_reset_error();
        }
        lifecycle_msgs__srv__ChangeState_Response__fini(&resp);
        lifecycle_msgs__srv__ChangeState_Request__fini(&req);
    }
}

static void serve_get_state(ecu_lifecycle *lc) {
    rcl_service_t *srv = &lc->sm.com_interface.srv_get_state;
    lifecycle_msgs__srv__GetState_Request req;
    lifecycle_msgs__srv__GetState_Response resp;
    rmw_request_id_t id;
    for (;;) {
        lifecycle_msgs__srv__GetState_Request__init(&req);
        if (rcl_take_request(srv, &id, &req) != RCL_RET_OK) {
            rcl_reset_error();
            lifecycle_msgs__srv__GetState_Request__fini(&req);
            return;
        }
        lifecycle_msgs__srv__GetState_Response__init(&resp);
        set_state(&resp.current_state, lc->sm.current_state);
        if (rcl_send_response(srv, &id, &resp) != RCL_RET_OK) {
            rcl_reset_error();
        }
        lifecycle_msgs__srv__GetState_Response__fini(&resp);
        lifecycle_msgs__srv__GetState_Request__fini(&req);
    }
}

static void serve_get_states(ecu_lifecycle *lc) {
    rcl_service_t *srv = &lc->sm.com_interface.srv_get_available_states;
    const rcl_lifecycle_transition_map_t *map = &lc->sm.transition_map;
    lifecycle_msgs__srv__GetAvailableStates_Request req;
    lifecycle_msgs__srv__GetAvailableStates_Response resp;
    rmw_request_id_t id;
    unsigned int i;
    for (;;) {
        lifecycle_msgs__srv__GetAvailableStates_Request__init(&req);
        if (rcl_take_request(srv, &id, &req) != RCL_RET_OK) {
            rcl_reset_error();
            lifecycle_msgs__srv__GetAvailableStates_Request__fini(&req);
            return;
        }
        lifecycle_msgs__srv__GetAvailableStates_Response__init(&resp);
        lifecycle_msgs__msg__State__Sequence__init(&resp.available_states, map->states_size);
        for (i = 0; i < map->states_size; i++) {
            set_state(&resp.available_states.data[i], &map->states[i]);
        }
        if (rcl_send_response(srv, &id, &resp) != RCL_RET_OK) {
            rcl_reset_error();
        }
        lifecycle_msgs__srv__GetAvailableStates_Response__fini(&resp);
        lifecycle_msgs__srv__GetAvailableStates_Request__fini(&req);
    }
}

/* get_available_transitions (the current state's) and get_transition_graph (all) */
static void serve_transitions(ecu_lifecycle *lc, int graph) {
    rcl_service_t *srv = graph ? &lc->sm.com_interface.srv_get_transition_graph
                               : &lc->sm.com_interface.srv_get_available_transitions;
    lifecycle_msgs__srv__GetAvailableTransitions_Request req;
    lifecycle_msgs__srv__GetAvailableTransitions_Response resp;
    rmw_request_id_t id;
    unsigned int i;
    for (;;) {
        const rcl_lifecycle_transition_t *ts = graph ? lc->sm.transition_map.transitions
                                                     : lc->sm.current_state->valid_transitions;
        unsigned int n = graph ? lc->sm.transition_map.transitions_size
                               : lc->sm.current_state->valid_transition_size;
        lifecycle_msgs__srv__GetAvailableTransitions_Request__init(&req);
        if (rcl_take_request(srv, &id, &req) != RCL_RET_OK) {
            rcl_reset_error();
            lifecycle_msgs__srv__GetAvailableTransitions_Request__fini(&req);
            return;
        }
        lifecycle_msgs__srv__GetAvailableTransitions_Response__init(&resp);
        lifecycle_msgs__msg__TransitionDescription__Sequence__init(&resp.available_transitions, n);
        for (i = 0; i < n; i++) {
            describe(&resp.available_transitions.data[i], &ts[i]);
        }
        if (rcl_send_response(srv, &id, &resp) != RCL_RET_OK) {
            rcl_reset_error();
        }
        lifecycle_msgs__srv__GetAvailableTransitions_Response__fini(&resp);
        lifecycle_msgs__srv__GetAvailableTransitions_Request__fini(&req);
    }
}

void ecu_lifecycle_serve(ecu_lifecycle *lc) {
    if (!lc->ready) {
        return;
    }
    serve_get_state(lc);
    serve_get_states(lc);
    serve_transitions(lc, 0);
    serve_transitions(lc, 1);
    serve_change_state(lc);  /* last: its callbacks may take their time */
}
