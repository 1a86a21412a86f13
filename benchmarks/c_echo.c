/* The floor's echo in C on rcl: answer every ping with one pre-serialized pong.
 *
 * Why: ecu_controller's CPU a tick is set beside the floor's echo. The Python
 * echo (benchmarks/floor.py) pays rclpy's cost on top of the middleware's; this
 * one pays only rcl + rmw_fastrtps + the kernel, on the same wait-take-publish
 * path ecu_controller takes (raw CDR in, serialized bytes out). Its CPU a
 * message is the least any rcl node on this middleware can spend a tick.
 *
 *   c_echo <in topic> <out topic> <pong CDR as hex> <lifetime s>
 *
 * Prints "ready" once both directions are matched, then, on SIGINT/SIGTERM or
 * after the lifetime, one JSON line {"answers": N, "cpu_s": S} (process CPU,
 * every thread, from the first answer to the last), as the Python echo does.
 * Types: sensor_msgs/Imu in, sensor_msgs/JointState out (the suite's pair);
 * QoS as QOS_SAMPLES: RELIABLE, KEEP_LAST 1000, VOLATILE.
 */
#define _POSIX_C_SOURCE 200809L

#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <rcl/rcl.h>
#include <rcl/error_handling.h>
#include <rmw/serialized_message.h>
#include <sensor_msgs/msg/imu.h>
#include <sensor_msgs/msg/joint_state.h>

static volatile sig_atomic_t g_stop = 0;

static void on_signal(int sig) { (void)sig; g_stop = 1; }

static double clock_s(clockid_t id) {
    struct timespec ts;
    clock_gettime(id, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static int die(const char *what) {
    fprintf(stderr, "c_echo: %s: %s\n", what, rcl_get_error_string().str);
    return 1;
}

static size_t from_hex(const char *hex, unsigned char *out, size_t cap) {
    size_t n = strlen(hex) / 2, i;
    if (n > cap) {
        return 0;
    }
    for (i = 0; i < n; i++) {
        unsigned int b;
        if (sscanf(hex + 2 * i, "%2x", &b) != 1) {
            return 0;
        }
        out[i] = (unsigned char)b;
    }
    return n;
}

static rmw_qos_profile_t samples_qos(void) {
    rmw_qos_profile_t q = rmw_qos_profile_default;
    q.reliability = RMW_QOS_POLICY_RELIABILITY_RELIABLE;
    q.history = RMW_QOS_POLICY_HISTORY_KEEP_LAST;
    q.depth = 1000;
    q.durability = RMW_QOS_POLICY_DURABILITY_VOLATILE;
    return q;
}

int main(int argc, char **argv) {
    static unsigned char pong_bytes[4096];
    rcl_allocator_t alloc = rcl_get_default_allocator();
    rcl_init_options_t io = rcl_get_zero_initialized_init_options();
    rcl_context_t context = rcl_get_zero_initialized_context();
    rcl_node_t node = rcl_get_zero_initialized_node();
    rcl_node_options_t no = rcl_node_get_default_options();
    rcl_publisher_t pub = rcl_get_zero_initialized_publisher();
    rcl_publisher_options_t po = rcl_publisher_get_default_options();
    rcl_subscription_t sub = rcl_get_zero_initialized_subscription();
    rcl_subscription_options_t so = rcl_subscription_get_default_options();
    rcl_wait_set_t ws = rcl_get_zero_initialized_wait_set();
    rcl_serialized_message_t in = rmw_get_zero_initialized_serialized_message();
    rcl_serialized_message_t pong = rmw_get_zero_initialized_serialized_message();
    long answers = 0;
    double cpu_first = 0.0, cpu_last = 0.0, end;
    size_t pubs = 0, subs = 0;

    if (argc != 5) {
        fprintf(stderr, "usage: c_echo IN_TOPIC OUT_TOPIC PONG_HEX LIFETIME_S\n");
        return 2;
    }
    pong.buffer = pong_bytes;
    pong.buffer_capacity = sizeof pong_bytes;
    pong.buffer_length = from_hex(argv[3], pong_bytes, sizeof pong_bytes);
    pong.allocator = alloc;
    if (pong.buffer_length == 0) {
        fprintf(stderr, "c_echo: pong %.40s...: not hex CDR of at most %zu bytes\n", argv[3],
                sizeof pong_bytes);
        return 2;
    }
    end = clock_s(CLOCK_MONOTONIC) + atof(argv[4]);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    if (rcl_init_options_init(&io, alloc) != RCL_RET_OK
        || rcl_init(0, NULL, &io, &context) != RCL_RET_OK) {
        return die("rcl_init");
    }
    if (rcl_node_init(&node, "floor_echo", "", &context, &no) != RCL_RET_OK) {
        return die("node");
    }
    po.qos = samples_qos();
    so.qos = samples_qos();
    if (rcl_publisher_init(&pub, &node, ROSIDL_GET_MSG_TYPE_SUPPORT(sensor_msgs, msg, JointState),
                           argv[2], &po) != RCL_RET_OK) {
        return die("publisher");
    }
    if (rcl_subscription_init(&sub, &node, ROSIDL_GET_MSG_TYPE_SUPPORT(sensor_msgs, msg, Imu),
                              argv[1], &so) != RCL_RET_OK) {
        return die("subscription");
    }
    if (rmw_serialized_message_init(&in, 1024, &alloc) != RMW_RET_OK) {
        return die("buffer");
    }
    if (rcl_wait_set_init(&ws, 1, 0, 0, 0, 0, 0, &context, alloc) != RCL_RET_OK) {
        return die("wait set");
    }
    /* matched both ways before "ready": a ping taken before would be lost to the bench */
    while (!g_stop && (subs < 1 || pubs < 1) && clock_s(CLOCK_MONOTONIC) < end) {
        struct timespec ten_ms = {0, 10000000L};
        if (rcl_publisher_get_subscription_count(&pub, &subs) != RCL_RET_OK
            || rcl_subscription_get_publisher_count(&sub, &pubs) != RCL_RET_OK) {
            return die("graph");
        }
        nanosleep(&ten_ms, NULL);
    }
    printf("ready\n");
    fflush(stdout);
    while (!g_stop && clock_s(CLOCK_MONOTONIC) < end) {
        rmw_message_info_t info = rmw_get_zero_initialized_message_info();
        int got = 0;
        if (rcl_wait_set_clear(&ws) != RCL_RET_OK
            || rcl_wait_set_add_subscription(&ws, &sub, NULL) != RCL_RET_OK) {
            return die("wait set");
        }
        if (rcl_wait(&ws, RCL_MS_TO_NS(100)) != RCL_RET_OK) {
            rcl_reset_error();  /* timeout (or a signal): look at the stop flag */
            continue;
        }
        while (rcl_take_serialized_message(&sub, &in, &info, NULL) == RCL_RET_OK) {
            if (answers == 0) {
                cpu_first = clock_s(CLOCK_PROCESS_CPUTIME_ID);
            }
            if (rcl_publish_serialized_message(&pub, &pong, NULL) != RCL_RET_OK) {
                return die("publish");
            }
            answers++;
            got = 1;
        }
        rcl_reset_error();
        if (got) {
            cpu_last = clock_s(CLOCK_PROCESS_CPUTIME_ID);
        }
    }
    printf("{\"answers\": %ld, \"cpu_s\": %.9f}\n", answers, cpu_last - cpu_first);
    fflush(stdout);
    pong.buffer = NULL;  /* static: not the allocator's */
    /* the process ends here: a failed clean-up is worth a line, not an exit code */
    if (rmw_serialized_message_fini(&in) != RMW_RET_OK || rcl_wait_set_fini(&ws) != RCL_RET_OK
        || rcl_subscription_fini(&sub, &node) != RCL_RET_OK
        || rcl_publisher_fini(&pub, &node) != RCL_RET_OK || rcl_node_fini(&node) != RCL_RET_OK
        || rcl_shutdown(&context) != RCL_RET_OK || rcl_context_fini(&context) != RCL_RET_OK
        || rcl_init_options_fini(&io) != RCL_RET_OK) {
        fprintf(stderr, "c_echo: clean-up: %s\n", rcl_get_error_string().str);
    }
    return 0;
}
