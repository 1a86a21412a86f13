/*
 * ecu_controller: pi_controller as a native rcl node in C -- no rclcpp, no Python.
 *
 * The same node seen from the graph: node name pi_controller (so the params file's
 * pi_controller section, the plant's commander_node and the tests' probes apply
 * unchanged; -r __node:=NAME renames it), topics sprung_accel and actuator_state in,
 * valve_voltage out, QOS_SAMPLES, /diagnostics with pi_controller's keys. One
 * answer per sprung_accel sample, stamped with that sample's stamp; the law, the
 * sample gate and the staleness watchdog are psr_ecu (ecu/include/psr_ecu.h), the
 * portable C the back-to-back tests hold equal to the Python core. This file is
 * the ROS plumbing only: raw CDR in and out (wire.c), the actuator_state pairing
 * (pairing.c), the parameters (params.c), and the loop: one rcl wait set, woken
 * by a sample or by the watchdog's next deadline (at most every 50 ms).
 *
 * pi_controller's docstring is the specification; docs/ECU.md "The native node"
 * says where this one differs. Gains change while running through ~/set_parameters
 * (what `ros2 param set` calls), validated by psr_ecu_set_gains (bumpless); the
 * rest is read at start.
 */
#define _GNU_SOURCE
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <fnmatch.h>
#include <math.h>
#include <sched.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <sys/utsname.h>
#include <time.h>
#include <unistd.h>

#include <rcl/rcl.h>
#include <rcl/error_handling.h>
#include <rcl/arguments.h>
#include <rcl/graph.h>
#include <rcl/logging.h>
#include <rcl_yaml_param_parser/parser.h>
#include <rcl_yaml_param_parser/types.h>
#include <rcutils/logging_macros.h>
#include <rmw/serialized_message.h>
#include <rosidl_runtime_c/string_functions.h>

#include <diagnostic_msgs/msg/diagnostic_array.h>
#include <diagnostic_msgs/msg/diagnostic_status.h>
#include <diagnostic_msgs/msg/key_value.h>
#include <rcl_interfaces/msg/parameter_type.h>
#include <rcl_interfaces/msg/parameter_value.h>
#include <rcl_interfaces/msg/set_parameters_result.h>
#include <rcl_interfaces/srv/get_parameters.h>
#include <rcl_interfaces/srv/set_parameters.h>
#include <sensor_msgs/msg/imu.h>
#include <sensor_msgs/msg/joint_state.h>

#include "ecu_node.h"
#include "lifecycle.h"

#define EXE "ecu_controller"
#define DEFAULT_NODE "pi_controller"
#define EXIT_OK 0
#define EXIT_ERROR 1
#define EXIT_USAGE 2
/* the longest the loop sleeps without looking at the watchdog and the stop flag */
#define MAX_POLL_NS 50000000LL
/* lockstep: how long the first answer waits for the plant's valve reader */
#define FIRST_ANSWER_WAIT_NS 5000000000LL
/* QOS_SAMPLES' depth: 1000 holds a 1 s stall */
#define SAMPLES_DEPTH 1000

/* an rcl call whose failure leaves nothing to do but clear its error */
#define CHECKED(call) do { if ((call) != RCL_RET_OK) { rcl_reset_error(); } } while (0)

static volatile sig_atomic_t g_stop = 0;
static const char *g_log = DEFAULT_NODE;  /* the logger's name: the node's */

#define LOG_INFO(...) RCUTILS_LOG_INFO_NAMED(g_log, __VA_ARGS__)
#define LOG_WARN(...) RCUTILS_LOG_WARN_NAMED(g_log, __VA_ARGS__)
#define LOG_ERROR(...) RCUTILS_LOG_ERROR_NAMED(g_log, __VA_ARGS__)

static void on_signal(int sig) {
    (void)sig;
    g_stop = 1;
}

static int64_t mono_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static int64_t wall_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void sleep_ns(int64_t ns) {
    struct timespec ts;
    ts.tv_sec = (time_t)(ns / 1000000000LL);
    ts.tv_nsec = (long)(ns % 1000000000LL);
    nanosleep(&ts, NULL);
}

static void error_line(const char *fmt, ...) {
    va_list ap;
    fprintf(stderr, EXE ": error: ");
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
    fflush(stderr);
}

/* -- the middleware's transports (nodes/dds_transport.py) -------------------------- */

static const char HEARTBEAT_WRITER[] =
    "    <data_writer profile_name=\"heartbeat_writers\" is_default_profile=\"true\">\n"
    "      <times>\n"
    "        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>\n"
    "      </times>\n"
    "    </data_writer>\n";

/* A profile file per content (FNV-1a of it in the name), written atomically: nodes
   start in parallel. NULL when it cannot be written. */
static const char *write_profile(const char *text, const char *kind, char *path, size_t size) {
    const char *dir = getenv("TMPDIR");
    uint64_t h = 1469598103934665603ULL;
    const char *c;
    char tmp[600];
    FILE *f;
    for (c = text; *c; c++) {
        h = (h ^ (unsigned char)*c) * 1099511628211ULL;
    }
    snprintf(path, size, "%s/pneumatic_suspension_ros-ecu-%s-%u-%012llx.xml",
             dir != NULL && dir[0] ? dir : "/tmp", kind, (unsigned)getuid(),
             (unsigned long long)(h & 0xffffffffffffULL));
    snprintf(tmp, sizeof tmp, "%s.%d.tmp", path, (int)getpid());
    f = fopen(tmp, "w");
    if (f == NULL) {
        return NULL;
    }
    fputs(text, f);
    if (fclose(f) != 0 || rename(tmp, path) != 0) {
        unlink(tmp);
        return NULL;
    }
    return path;
}

static int profile_env_set(void) {
    const char *a = getenv("FASTRTPS_DEFAULT_PROFILES_FILE");
    const char *b = getenv("FASTDDS_DEFAULT_PROFILES_FILE");
    return (a != NULL && a[0]) || (b != NULL && b[0]);
}

/* UDP only (a publish to a dead reader's shared-memory port can block for 1 s), the
   writers' heartbeat every 50 ms; before rcl_init creates the participant. The note
   for the log goes into note. */
static void configure_transport(char *note, size_t size) {
    static char path[512];
    const char *rmw = getenv("RMW_IMPLEMENTATION");
    const char *range = getenv("ROS_AUTOMATIC_DISCOVERY_RANGE");
    const char *lo = getenv("ROS_LOCALHOST_ONLY");
    const char *builtin;
    if (rmw == NULL || rmw[0] == '\0') {
        rmw = "rmw_fastrtps_cpp";
    }
    if (strncmp(rmw, "rmw_fastrtps", 12) != 0) {
        snprintf(note, size, "transport: left to %s", rmw);
        return;
    }
    if (profile_env_set()) {
        const char *k = getenv("FASTRTPS_DEFAULT_PROFILES_FILE") != NULL
            ? "FASTRTPS_DEFAULT_PROFILES_FILE" : "FASTDDS_DEFAULT_PROFILES_FILE";
        snprintf(note, size, "transport: the Fast DDS profile %s (%s) decides; a shared-memory "
                 "transport there can delay the fail-safe by its health check", getenv(k), k);
        return;
    }
    if (lo != NULL && strcmp(lo, "1") == 0) {  /* deprecated, but rcl still honours it */
        unsetenv("ROS_LOCALHOST_ONLY");
        range = "LOCALHOST";
    }
    if (range != NULL && strcmp(range, "LOCALHOST") == 0) {
        const char *peers_env = getenv("ROS_STATIC_PEERS");
        char peers[1024], locators[2048], text[6144], *save = NULL, *p;
        int n = 0;
        snprintf(peers, sizeof peers, "%s", peers_env != NULL ? peers_env : "");
        snprintf(locators, sizeof locators,
                 "            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>\n");
        for (p = strtok_r(peers, "; ", &save); p != NULL; p = strtok_r(NULL, "; ", &save)) {
            size_t used = strlen(locators);
            snprintf(locators + used, sizeof locators - used,
                     "            <locator><udpv4><address>%s</address></udpv4></locator>\n", p);
            n++;
        }
        snprintf(text, sizeof text,
                 "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>\n"
                 "<!-- written by ecu_controller: %s -->\n"
                 "<dds xmlns=\"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles\">\n"
                 "  <profiles>\n"
                 "    <transport_descriptors>\n"
                 "      <transport_descriptor>\n"
                 "        <transport_id>udp_localhost</transport_id>\n"
                 "        <type>UDPv4</type>\n"
                 "%s"
                 "        <maxInitialPeersRange>32</maxInitialPeersRange>\n"
                 "      </transport_descriptor>\n"
                 "    </transport_descriptors>\n"
                 "    <participant profile_name=\"udp_localhost_participant\" "
                 "is_default_profile=\"true\">\n"
                 "      <rtps>\n"
                 "        <builtin>\n"
                 "          <metatrafficUnicastLocatorList><locator/></metatrafficUnicastLocatorList>\n"
                 "          <initialPeersList>\n%s          </initialPeersList>\n"
                 "        </builtin>\n"
                 "        <userTransports><transport_id>udp_localhost</transport_id></userTransports>\n"
                 "        <useBuiltinTransports>false</useBuiltinTransports>\n"
                 "      </rtps>\n"
                 "    </participant>\n"
                 "%s  </profiles>\n"
                 "</dds>\n",
                 n ? "UDP, localhost and static peers" : "UDP on 127.0.0.1 only",
                 n ? "" : "        <interfaceWhiteList><address>127.0.0.1</address>"
                          "</interfaceWhiteList>\n",
                 locators, HEARTBEAT_WRITER);
        if (write_profile(text, "udp-localhost", path, sizeof path) == NULL) {
            snprintf(note, size, "transport: could not write a UDP profile under %s; Fast DDS's "
                     "defaults (shared memory) apply", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp");
            return;
        }
        setenv("FASTRTPS_DEFAULT_PROFILES_FILE", path, 1);
        setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SYSTEM_DEFAULT", 1);
        snprintf(note, size, "transport: UDP on %s, no shared memory (a publish to a dead "
                 "reader's shared-memory port can block for 1 s)",
                 n ? "localhost and static peers" : "127.0.0.1 only");
        return;
    }
    builtin = getenv("FASTDDS_BUILTIN_TRANSPORTS");
    if (builtin != NULL && builtin[0] && strcmp(builtin, "UDPv4") != 0) {
        snprintf(note, size, "transport: FASTDDS_BUILTIN_TRANSPORTS=%s as set; with shared memory "
                 "a publish to a dead reader can block the fail-safe for 1 s", builtin);
    } else {
        setenv("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4", 1);
        snprintf(note, size, "transport: UDPv4 only, no shared memory");
    }
    {  /* and the writers' heartbeat profile on its own (use_heartbeat_profile) */
        char text[1024];
        snprintf(text, sizeof text,
                 "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
                 "<!-- ecu_controller: writers send a heartbeat every 50 ms -->\n"
                 "<dds xmlns=\"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles\">\n"
                 "  <profiles>\n%s  </profiles>\n</dds>\n", HEARTBEAT_WRITER);
        if (write_profile(text, "heartbeat", path, sizeof path) != NULL) {
            setenv("FASTRTPS_DEFAULT_PROFILES_FILE", path, 1);
        }
    }
}

/* -- scheduling (nodes/scheduling.py) ---------------------------------------------- */

/* what this process asked for and got (scheduling.GOT): reported at the end of every
   /diagnostics status in scheduling.GOT's order, so a run at normal priority says so, and why */
#define SCHED_TEXT 160
static struct {
    char asked[SCHED_TEXT], got[SCHED_TEXT], why[SCHED_TEXT], slack[SCHED_TEXT],
        affinity[SCHED_TEXT], wake[SCHED_TEXT];
} sched_report;

/* CAP_SYS_NICE in /proc/self/status CapEff (linux/capability.h: bit 23) */
static int has_cap_sys_nice(void) {
    char line[256];
    int has = 0;
    FILE *f = fopen("/proc/self/status", "r");
    if (f == NULL) {
        return 0;
    }
    while (fgets(line, sizeof line, f) != NULL) {
        if (strncmp(line, "CapEff:", 7) == 0) {
            unsigned long long caps = strtoull(line + 7, NULL, 16);
            has = (int)((caps >> 23) & 1ULL);
            break;
        }
    }
    fclose(f);
    return has;
}

/* why SCHED_FIFO at priority will be refused, or "" (scheduling.fifo_permission) */
static const char *fifo_permission(int64_t priority, char *buf, size_t size) {
    struct rlimit rl;
    long long limit = 0;
    if (getrlimit(RLIMIT_RTPRIO, &rl) == 0) {
        limit = rl.rlim_cur == RLIM_INFINITY ? 99 : (long long)rl.rlim_cur;
    }
    if (has_cap_sys_nice() || limit >= priority) {
        buf[0] = '\0';
    } else {
        snprintf(buf, size, "RLIMIT_RTPRIO %lld < %lld and no CAP_SYS_NICE", limit,
                 (long long)priority);
    }
    return buf;
}


static int thread_named(const char *tid, const char *prefix) {
    char path[320], comm[32] = "";
    FILE *f;
    snprintf(path, sizeof path, "/proc/self/task/%s/comm", tid);
    f = fopen(path, "r");
    if (f == NULL) {
        return 0;
    }
    if (fgets(comm, sizeof comm, f) == NULL) {
        comm[0] = '\0';
    }
    fclose(f);
    return strncmp(comm, prefix, strlen(prefix)) == 0;
}

/* fifo > 0: SCHED_FIFO at it (but Fast DDS's dds.asyn threads); cpu >= 0: pin to it.
   0, or the errno of the first refusal. */
static int each_thread(int fifo, int cpu) {
    DIR *d = opendir("/proc/self/task");
    struct dirent *e;
    int refused = 0;
    if (d == NULL) {
        return errno;
    }
    while ((e = readdir(d)) != NULL) {
        pid_t tid;
        if (e->d_name[0] == '.') {
            continue;
        }
        tid = (pid_t)atoi(e->d_name);
        if (fifo > 0 && !thread_named(e->d_name, "dds.asyn")) {
            struct sched_param sp;
            sp.sched_priority = fifo;
            if (sched_setscheduler(tid, SCHED_FIFO, &sp) != 0 && !refused) {
                refused = errno;
            }
        }
        if (cpu >= 0) {
            cpu_set_t set;
            CPU_ZERO(&set);
            CPU_SET(cpu, &set);
            if (sched_setaffinity(tid, sizeof set, &set) != 0 && !refused) {
                refused = errno;
            }
        }
    }
    closedir(d);
    return refused;
}

/* struct sched_attr (linux/sched/types.h); glibc has no wrapper for sched_setattr */
typedef struct {
    uint32_t size, sched_policy;
    uint64_t sched_flags;
    int32_t sched_nice;
    uint32_t sched_priority;
    uint64_t sched_runtime, sched_deadline, sched_period;
    uint32_t sched_util_min, sched_util_max;
} ecu_sched_attr;

/* scheduling.set_fair_slice: the EEVDF slice `slice_us` on every thread (normal priority) */
static void set_fair_slice(int64_t slice_us) {
#if defined(SYS_sched_setattr) && defined(SYS_sched_getattr)
    DIR *d;
    struct dirent *e;
    int refused = 0;
    ecu_sched_attr back;
    uint64_t ns = (uint64_t)(slice_us < 100 ? 100 : slice_us) * 1000u;
    char why[SCHED_TEXT];
    if (slice_us <= 0) {
        return;
    }
    d = opendir("/proc/self/task");
    if (d == NULL) {
        refused = errno;
    }
    while (d != NULL && (e = readdir(d)) != NULL) {
        ecu_sched_attr a;
        pid_t tid;
        if (e->d_name[0] == '.') {
            continue;
        }
        tid = (pid_t)atoi(e->d_name);
        memset(&a, 0, sizeof a);
        a.size = (uint32_t)sizeof a;
        a.sched_policy = SCHED_OTHER;
        errno = 0;
        a.sched_nice = (int32_t)getpriority(PRIO_PROCESS, (id_t)tid);  /* keep the nice value */
        a.sched_runtime = ns;
        if (syscall(SYS_sched_setattr, tid, &a, 0u) != 0 && !refused) {
            refused = errno;
        }
    }
    if (d != NULL) {
        closedir(d);
    }
    memset(&back, 0, sizeof back);
    if (refused) {
        snprintf(why, sizeof why, "sched_slice_us %lld: refused ([Errno %d] %s)",
                 (long long)slice_us, refused, strerror(refused));
    } else if (syscall(SYS_sched_getattr, 0, &back, (unsigned)sizeof back, 0u) != 0
               || back.sched_runtime != ns) {
        struct utsname u;
        snprintf(why, sizeof why, "sched_slice_us %lld: this kernel (%s) keeps its default "
                 "slice (custom slices need Linux >= 6.12)", (long long)slice_us,
                 uname(&u) == 0 ? u.release : "?");
    } else {
        LOG_INFO("normal priority with a %llu us EEVDF slice (sched_slice_us)",
                 (unsigned long long)(ns / 1000u));
        snprintf(sched_report.got, SCHED_TEXT, "normal, slice %llu us",
                 (unsigned long long)(ns / 1000u));
        return;
    }
    LOG_WARN("%s; the kernel's default slice stays", why);
    if (sched_report.why[0]) {
        size_t used = strlen(sched_report.why);
        snprintf(sched_report.why + used, SCHED_TEXT - used, "; %s", why);
    } else {
        snprintf(sched_report.why, SCHED_TEXT, "%s", why);
    }
#else
    (void)slice_us;
#endif
}

/* 1 when SCHED_FIFO was granted */
static int set_realtime_priority(int64_t priority) {
    int refused;
    char why[96];
    if (priority <= 0) {
        snprintf(sched_report.asked, SCHED_TEXT, "normal");
        snprintf(sched_report.got, SCHED_TEXT, "normal");
        fifo_permission(1, why, sizeof why);  /* would any FIFO priority be granted here? */
        snprintf(sched_report.why, SCHED_TEXT, "sched_priority 0%s%s",
                 why[0] ? "; SCHED_FIFO not permitted: " : "", why);
        LOG_INFO("normal scheduling (%s)", sched_report.why);
        return 0;
    }
    snprintf(sched_report.asked, SCHED_TEXT, "SCHED_FIFO %lld", (long long)priority);
    refused = each_thread((int)priority, -1);
    if (refused) {
        if (fifo_permission(priority, why, sizeof why)[0] == '\0') {
            snprintf(why, sizeof why, "[Errno %d] %s", refused, strerror(refused));
        }
        LOG_WARN("sched_priority %lld: SCHED_FIFO refused (%s); running at normal "
                 "priority (docs/INSTALL.md, 'Realtime priority')", (long long)priority, why);
        snprintf(sched_report.got, SCHED_TEXT, "normal");
        snprintf(sched_report.why, SCHED_TEXT, "%s", why);
        return 0;
    }
    LOG_INFO("running SCHED_FIFO at priority %lld", (long long)priority);
    snprintf(sched_report.got, SCHED_TEXT, "SCHED_FIFO %lld", (long long)priority);
    return 1;
}

/* the calling thread's timer slack, read back (scheduling.set_timer_slack): set from the
   thread that runs the loop, before it starts any other */
static void set_timer_slack(int64_t ns) {
    int got;
    if (prctl(PR_SET_TIMERSLACK, (unsigned long)ns, 0, 0, 0) != 0
        || (got = prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)) < 0) {
        LOG_WARN("timer_slack_ns %lld: prctl refused ([Errno %d] %s); the thread keeps its own",
                 (long long)ns, errno, strerror(errno));
        snprintf(sched_report.slack, SCHED_TEXT, "%lld ns asked: refused ([Errno %d] %s)",
                 (long long)ns, errno, strerror(errno));
        return;
    }
    if (ns != 50000) {
        LOG_INFO("timer_slack_ns: the loop's thread has %d ns of timer slack", got);
    }
    snprintf(sched_report.slack, SCHED_TEXT, "%d ns", got);
}

/* the controller's CPU: the second allowed one, only when asked (on) */
static void pin_controller(const char *setting) {
    cpu_set_t allowed;
    int cpus[CPU_SETSIZE], n = 0, i, cpu, refused;
    snprintf(sched_report.affinity, SCHED_TEXT, "%s: not pinned", setting);
    if (strcmp(setting, "on") != 0 || sched_getaffinity(0, sizeof allowed, &allowed) != 0) {
        return;
    }
    for (i = 0; i < CPU_SETSIZE; i++) {
        if (CPU_ISSET(i, &allowed)) {
            cpus[n++] = i;
        }
    }
    if (n < 2) {
        return;
    }
    cpu = cpus[1 % n];
    refused = each_thread(0, cpu);
    if (refused) {
        LOG_WARN("cpu_affinity %s: pinning controller to CPU %d refused ([Errno %d] %s); "
                 "running unpinned", setting, cpu, refused, strerror(refused));
        snprintf(sched_report.affinity, SCHED_TEXT, "%s: CPU %d refused ([Errno %d] %s)",
                 setting, cpu, refused, strerror(refused));
        return;
    }
    LOG_INFO("cpu_affinity %s: controller pinned to CPU %d", setting, cpu);
    snprintf(sched_report.affinity, SCHED_TEXT, "%s: CPU %d", setting, cpu);
}

/* the 0 us PM QoS request, held while running (scheduling.hold_cpu_wake_latency) */
static int hold_cpu_wake_latency(const char *setting) {
    static const char path[] = "/dev/cpu_dma_latency";
    int32_t zero = 0;
    int fd;
    if (strcmp(setting, "off") == 0) {
        snprintf(sched_report.wake, SCHED_TEXT, "%s: not asked", setting);
        return -1;
    }
    fd = open(path, O_WRONLY | O_CLOEXEC);
    if (fd < 0) {
        int e = errno;
        snprintf(sched_report.wake, SCHED_TEXT, "%s: %s refused (%s)", setting, path, strerror(e));
        if (strcmp(setting, "on") == 0) {
            LOG_WARN("cpu_wake_latency %s: %s refused (%s); idle CPUs may sleep deep, which "
                     "delays each message's wake-up (docs/NODES.md)", setting, path, strerror(e));
        } else {
            LOG_INFO("cpu_wake_latency %s: %s refused (%s); idle CPUs may sleep deep, which "
                     "delays each message's wake-up (docs/NODES.md)", setting, path, strerror(e));
        }
        return -1;
    }
    if (write(fd, &zero, sizeof zero) != (ssize_t)sizeof zero) {
        int e = errno;
        LOG_WARN("cpu_wake_latency %s: writing %s failed (%s); no request held", setting, path,
                 strerror(e));
        snprintf(sched_report.wake, SCHED_TEXT, "%s: writing %s failed (%s)", setting, path,
                 strerror(e));
        close(fd);
        return -1;
    }
    LOG_INFO("cpu_wake_latency %s: holding a 0 us PM QoS request on %s", setting, path);
    snprintf(sched_report.wake, SCHED_TEXT, "%s: 0 us held", setting);
    return fd;
}

/* -- the rig mode's end conditions (loop/run_end.py) ------------------------------- */

typedef struct {
    int64_t start_ns, duration_ns, start_timeout_ns, idle_timeout_ns, first_ns, last_ns;
    int seen;
} run_end;

static int run_end_check(const run_end *r, int64_t now, char *why, size_t size) {
    if (!r->seen) {
        if (r->start_timeout_ns && now - r->start_ns > r->start_timeout_ns) {
            snprintf(why, size, "no sample arrived within %g s", (double)r->start_timeout_ns * 1e-9);
            return 1;
        }
        return 0;
    }
    if (r->idle_timeout_ns) {
        if (now - r->last_ns > r->idle_timeout_ns) {
            snprintf(why, size, "samples stopped arriving: none for %.3f s (limit %g s)",
                     (double)(now - r->last_ns) * 1e-9, (double)r->idle_timeout_ns * 1e-9);
            return 1;
        }
        if (now - r->first_ns > r->duration_ns + r->idle_timeout_ns) {
            snprintf(why, size, "the run's duration is over: %.3f s since the first sample "
                     "(duration %g s + %g s)", (double)(now - r->first_ns) * 1e-9,
                     (double)r->duration_ns * 1e-9, (double)r->idle_timeout_ns * 1e-9);
            return 1;
        }
    }
    return 0;
}

/* -- the node ---------------------------------------------------------------------- */

typedef struct {
    rcl_context_t context;
    rcl_node_t node;
    rcl_allocator_t alloc;
    rcl_publisher_t pub, diag_pub;
    rcl_subscription_t accel_sub, act_sub;
    rcl_service_t set_srv, get_srv;
    int have_pub, have_diag, have_accel, have_act, have_set, have_get;
    ecu_settings set;
    psr_ecu_state st;
    ecu_pairing pairs;
    ecu_valve_encoder enc;
    rcl_serialized_message_t buf;
    run_end end;
    int realtime, integrated, judged, pairing, done, exit_code;
    int64_t dt_ns, stale_ns, n_steps;
    int64_t sim_now_ns;
    int64_t await_readers;
    uint64_t undecodable_accel, undecodable_act, layout_rejected;
    double failsafe_sent_ms;
    uint64_t reported_rejected, reported_saturated;
    int64_t diag_t0, diag_next;
    uint64_t diag_count0;
    char name[256];
    /* managed (lifecycle.h): the machine, what the valve may be told, an error while active */
    ecu_lifecycle lc;
    ecu_valve_states valve;
    int release;               /* cleanup/error processing: the loop closes the inputs */
    char fault[160];
    uint64_t lc_zero_commands; /* 0 V commands of the lifecycle (deactivate, error, shutdown) */
    /* a start value refused with autostart false: every configure refuses with it (named),
       the node up unconfigured on the defaults, only autostart declared (pi_controller's
       ParamNode.start_error) */
    char start_error[512];
} ecu_node;

/* Steady wall time in realtime (what a valve holds a command for), else sim time: the
   newest sample's stamp. Why not /clock, as pi_controller: a lockstep plant advances
   only on our answers, so its /clock is never more than a tick past the newest sample
   and the watchdog decides the same; not taking /clock halves the controller's
   wake-ups and messages a tick. */
static int64_t now_ns(const ecu_node *n) {
    return n->realtime ? mono_ns() : n->sim_now_ns;
}

static uint64_t rejected_total(const psr_ecu_counters *c) {
    return c->verdicts[PSR_ECU_NON_FINITE] + c->verdicts[PSR_ECU_OUT_OF_RANGE]
        + c->verdicts[PSR_ECU_DUPLICATE] + c->verdicts[PSR_ECU_OUT_OF_ORDER];
}

/* one key=value of a report; the value as diagnostics._fmt writes it */
typedef struct {
    char key[40];
    char value[SCHED_TEXT];
} kv;

static void put_f(kv *v, size_t *n, const char *key, double x) {
    snprintf(v[*n].key, sizeof v[*n].key, "%s", key);
    if (isnan(x)) {
        snprintf(v[*n].value, sizeof v[*n].value, "nan");
    } else {
        snprintf(v[*n].value, sizeof v[*n].value, "%.6g", x);
    }
    (*n)++;
}

static void put_i(kv *v, size_t *n, const char *key, long long x) {
    snprintf(v[*n].key, sizeof v[*n].key, "%s", key);
    snprintf(v[*n].value, sizeof v[*n].value, "%lld", x);
    (*n)++;
}

static void put_s(kv *v, size_t *n, const char *key, const char *s) {
    snprintf(v[*n].key, sizeof v[*n].key, "%s", key);
    snprintf(v[*n].value, sizeof v[*n].value, "%s", s);
    (*n)++;
}

/* the process's scheduling, as every Python node ends its report with (scheduling_values):
   only what was decided so far, in that order */
static void put_scheduling(kv *v, size_t *k) {
    if (sched_report.asked[0]) {
        put_s(v, k, "sched_asked", sched_report.asked);
    }
    if (sched_report.got[0]) {
        put_s(v, k, "sched_got", sched_report.got);
    }
    if (sched_report.why[0]) {
        put_s(v, k, "sched_why", sched_report.why);
    }
    if (sched_report.slack[0]) {
        put_s(v, k, "timer_slack", sched_report.slack);
    }
    if (sched_report.affinity[0]) {
        put_s(v, k, "cpu_affinity", sched_report.affinity);
    }
    if (sched_report.wake[0]) {
        put_s(v, k, "cpu_wake_latency", sched_report.wake);
    }
}

/* the status pi_controller._status reports, with the same keys in the same order */
static void send_status(ecu_node *n, uint8_t level, const char *text, const kv *v, size_t k);

/* lifecycle_state, activations, inactive_answers, held_zero_commands (pi_controller's) */
static size_t put_lifecycle(const ecu_node *n, kv *v, size_t k) {
    put_s(v, &k, "lifecycle_state", ecu_valve_state_name(&n->valve));
    put_i(v, &k, "activations", (long long)n->valve.activations);
    put_i(v, &k, "inactive_answers", (long long)n->valve.zero_answers);
    put_i(v, &k, "held_zero_commands", (long long)n->valve.held_zeros);
    return k;
}

/* unconfigured (or finalized): no law, no valve commands; the state and the counts */
static void publish_unconfigured(ecu_node *n) {
    kv v[8];
    size_t k = 0;
    psr_ecu_counters c;
    char text[160];
    psr_ecu_get_counters(&n->st, &c);
    k = put_lifecycle(n, v, k);
    put_i(v, &k, "answered", (long long)c.answered);
    snprintf(text, sizeof text, "%s: no valve commands (configure, then activate)",
             ecu_valve_state_name(&n->valve));
    send_status(n, diagnostic_msgs__msg__DiagnosticStatus__OK, text, v, k);
}

static void publish_diagnostics(ecu_node *n) {
    psr_ecu_counters c;
    psr_ecu_law_status law;
    psr_ecu_gains g;
    kv v[56];
    size_t k = 0, i;
    int64_t age = 0, t = mono_ns();
    int has_age;
    uint8_t level;
    char text[160] = "";
    uint64_t new_rejected, new_saturated, accepted;
    if (!n->have_diag) {
        return;
    }
    if (!ecu_valve_configured(&n->valve)) {
        publish_unconfigured(n);
        return;
    }
    psr_ecu_get_counters(&n->st, &c);
    psr_ecu_get_law_status(&n->st, &law);
    psr_ecu_get_gains(&n->st, &g);
    has_age = psr_ecu_input_age_ns(&n->st, now_ns(n), &age);
    new_rejected = rejected_total(&c) - n->reported_rejected;
    new_saturated = c.saturated - n->reported_saturated;
    n->reported_rejected = rejected_total(&c);
    n->reported_saturated = c.saturated;
    accepted = c.verdicts[PSR_ECU_ACCEPTED] + c.verdicts[PSR_ECU_RESUMED];
    if (psr_ecu_failsafe(&n->st)) {
        level = diagnostic_msgs__msg__DiagnosticStatus__ERROR;
        snprintf(text, sizeof text, "sprung_accel stale for %.0f ms: valve 0 V until fresh data",
                 has_age ? (double)age * 1e-6 : 0.0);
    } else if (accepted == 0) {
        level = diagnostic_msgs__msg__DiagnosticStatus__WARN;
        snprintf(text, sizeof text, "waiting for sprung_accel");
    } else if (!ecu_valve_drives(&n->valve)) {
        level = diagnostic_msgs__msg__DiagnosticStatus__OK;
        snprintf(text, sizeof text, "%s: valve 0 V (activate to engage)",
                 ecu_valve_state_name(&n->valve));
    } else {
        if (new_rejected) {
            snprintf(text, sizeof text, "%llu sample(s) rejected", (unsigned long long)new_rejected);
        }
        if (new_saturated) {
            size_t used = strlen(text);
            snprintf(text + used, sizeof text - used, "%soutput saturated on %llu sample(s)",
                     used ? "; " : "", (unsigned long long)new_saturated);
        }
        level = text[0] ? diagnostic_msgs__msg__DiagnosticStatus__WARN
                        : diagnostic_msgs__msg__DiagnosticStatus__OK;
        if (!text[0]) {
            snprintf(text, sizeof text, "running");
        }
    }
    if (t > n->diag_t0) {
        put_f(v, &k, "rate_hz", (double)(c.answered - n->diag_count0) / ((double)(t - n->diag_t0) * 1e-9));
    }
    n->diag_t0 = t;
    n->diag_count0 = c.answered;
    put_i(v, &k, "answered", (long long)c.answered);
    put_i(v, &k, "held_answers", (long long)c.held);
    put_i(v, &k, "rejected_samples", (long long)rejected_total(&c));
    put_i(v, &k, "accepted", (long long)accepted);
    put_i(v, &k, "rejected", (long long)rejected_total(&c));
    put_i(v, &k, "rejected_non_finite", (long long)c.verdicts[PSR_ECU_NON_FINITE]);
    put_i(v, &k, "rejected_out_of_range", (long long)c.verdicts[PSR_ECU_OUT_OF_RANGE]);
    put_i(v, &k, "rejected_jump", 0);  /* the controller's gate has no jump limit */
    put_i(v, &k, "rejected_duplicate", (long long)c.verdicts[PSR_ECU_DUPLICATE]);
    put_i(v, &k, "rejected_out_of_order", (long long)c.verdicts[PSR_ECU_OUT_OF_ORDER]);
    put_i(v, &k, "stale_events", n->judged ? (long long)c.trips : 0);
    put_f(v, &k, "failsafe_sent_ms", n->failsafe_sent_ms);
    put_f(v, &k, "input_age_ms", has_age ? (double)age * 1e-6 : -1.0);
    put_f(v, &k, "stale_timeout_ms", (double)n->stale_ns * 1e-6);
    put_s(v, &k, "failsafe", psr_ecu_failsafe(&n->st) ? "True" : "False");
    put_i(v, &k, "saturated_samples", (long long)c.saturated);
    put_i(v, &k, "saturated_last_period", (long long)new_saturated);
    put_s(v, &k, "saturated_now", law.saturated ? "True" : "False");
    put_s(v, &k, "law", psr_ecu_law_name(g.law));
    put_i(v, &k, "undecodable_sprung_accel", (long long)n->undecodable_accel);
    if (n->pairing) {
        char key[40];
        put_i(v, &k, "unpaired_sprung_accel", (long long)n->pairs.unpaired_accel);
        put_i(v, &k, "unpaired_actuator_state", (long long)n->pairs.unpaired_actuator);
        put_i(v, &k, "rejected_actuator_state", (long long)(c.actuator_rejected + n->layout_rejected));
        put_i(v, &k, "undecodable_actuator_state", (long long)n->undecodable_act);
        put_s(v, &k, "pairing", n->pairs.exact ? "exact" : "newest");
        for (i = 0; i < ECU_PAIR_AGE_BINS; i++) {
            snprintf(key, sizeof key, "actuator_age_%zu_ticks", i);
            put_i(v, &k, key, (long long)n->pairs.age_counts[i]);
        }
    }
    put_f(v, &k, "kp", g.kp);
    put_f(v, &k, "Ti", g.Ti);
    put_f(v, &k, "Td", g.Td);
    put_f(v, &k, "u_min", g.u_min);
    put_f(v, &k, "u_max", g.u_max);
    put_f(v, &k, "last_voltage", ecu_valve_drives(&n->valve) ? (double)law.output : 0.0);
    k = put_lifecycle(n, v, k);
    send_status(n, level, text, v, k);
}

static void send_status(ecu_node *n, uint8_t level, const char *text, const kv *v, size_t k) {
    diagnostic_msgs__msg__DiagnosticArray msg;
    diagnostic_msgs__msg__DiagnosticStatus *ds;
    int64_t stamp;
    size_t i, n_sched = 0;
    kv sched[6];
    diagnostic_msgs__msg__DiagnosticArray__init(&msg);
    stamp = n->realtime ? wall_ns() : n->sim_now_ns;
    msg.header.stamp.sec = (int32_t)(stamp / 1000000000LL);
    msg.header.stamp.nanosec = (uint32_t)(stamp % 1000000000LL);
    diagnostic_msgs__msg__DiagnosticStatus__Sequence__init(&msg.status, 1);
    ds = &msg.status.data[0];
    ds->level = level;
    {
        char name[600];
        snprintf(name, sizeof name, "%s: %s", n->name, n->name);
        rosidl_runtime_c__String__assign(&ds->name, name);
    }
    rosidl_runtime_c__String__assign(&ds->message, text);
    rosidl_runtime_c__String__assign(&ds->hardware_id, "quarter_car");
    put_scheduling(sched, &n_sched);
    diagnostic_msgs__msg__KeyValue__Sequence__init(&ds->values, k + n_sched);
    for (i = 0; i < k + n_sched; i++) {
        const kv *e = i < k ? &v[i] : &sched[i - k];
        rosidl_runtime_c__String__assign(&ds->values.data[i].key, e->key);
        rosidl_runtime_c__String__assign(&ds->values.data[i].value, e->value);
    }
    if (rcl_publish(&n->diag_pub, &msg, NULL) != RCL_RET_OK) {
        rcl_reset_error();
    }
    diagnostic_msgs__msg__DiagnosticArray__fini(&msg);
}

static void maybe_diagnostics(ecu_node *n) {
    int64_t t = mono_ns();
    if (t >= n->diag_next) {
        publish_diagnostics(n);
        n->diag_next = t + 1000000000LL;  /* once a second on the steady clock */
    }
}

static void publish_valve(ecu_node *n, int64_t stamp_ns, double u) {
    rcl_serialized_message_t m = rmw_get_zero_initialized_serialized_message();
    if (!n->have_pub) {  /* unconfigured: no valve writer */
        return;
    }
    ecu_valve_encode(&n->enc, stamp_ns, u);
    m.buffer = n->enc.buf;
    m.buffer_length = n->enc.size;
    m.buffer_capacity = sizeof n->enc.buf;
    m.allocator = n->alloc;
    if (rcl_publish_serialized_message(&n->pub, &m, NULL) != RCL_RET_OK) {
        LOG_WARN("valve_voltage: publish failed (%s)", rcl_get_error_string().str);
        rcl_reset_error();
    }
}

static size_t valve_readers(ecu_node *n) {
    size_t count = 0;
    if (rcl_publisher_get_subscription_count(&n->pub, &count) != RCL_RET_OK) {
        rcl_reset_error();
        return 0;
    }
    return count;
}

/* Lockstep: hold the first answer until our writer has matched its readers (the plant
   starts when its reader matched us; an answer sent before our side matched is lost). */
static void wait_for_valve_readers(ecu_node *n) {
    size_t need = (size_t)n->await_readers;
    int64_t deadline = mono_ns() + FIRST_ANSWER_WAIT_NS;
    n->await_readers = 0;
    while (valve_readers(n) < need && mono_ns() < deadline) {
        sleep_ns(1000000);
    }
    if (valve_readers(n) < need) {
        LOG_WARN("valve_voltage has %zu of %zu subscribers after 5 s; answering anyway",
                 valve_readers(n), need);
    }
}

/* what step or poll asked for: a 0 V (trip or repeat), with the trip's log lines */
static void zero_command(ecu_node *n, const psr_ecu_command *cmd, int64_t now) {
    int64_t age = 0, sent = 0, last_stamp = 0;
    if (!cmd->zero) {
        return;
    }
    publish_valve(n, cmd->zero_stamp_ns, 0.0);  /* first: logging may take its time */
    if (cmd->action != PSR_ECU_ACTION_TRIP) {
        return;
    }
    psr_ecu_input_age_ns(&n->st, now, &age);
    psr_ecu_input_age_ns(&n->st, now_ns(n), &sent);
    psr_ecu_last_stamp_ns(&n->st, &last_stamp);
    n->failsafe_sent_ms = (double)sent * 1e-6;
    LOG_ERROR("sprung_accel stale: no good sample for %.1f ms (limit %g ms): valve 0 V, "
              "integrator reset", (double)age * 1e-6, (double)n->stale_ns * 1e-6);
    LOG_INFO("fail-safe: 0 V sent %.3f ms after the last good sample (stamp %lld ns, detected "
             "at %.3f ms); the 0 V is stamped %lld ns", (double)sent * 1e-6,
             (long long)last_stamp, (double)age * 1e-6,
             (long long)cmd->zero_stamp_ns);
    publish_diagnostics(n);  /* the ERROR now, not at the next 1 Hz report */
}

static void on_fault(ecu_node *n, double u);

/* one reading: sprung_accel sample t (with its actuator_state if the law needs it) */
static void answer(ecu_node *n, int64_t t, double a, int has, const double reading[3]) {
    psr_ecu_sample s;
    psr_ecu_command cmd;
    int was_failsafe = psr_ecu_failsafe(&n->st);
    /* lockstep: a sample is judged at its own stamp, on the sim-time axis of /clock */
    int64_t now = n->realtime ? mono_ns() : t;
    double u;
    if (!ecu_valve_configured(&n->valve)) {  /* in flight across a cleanup: no answer */
        return;
    }
    if (!n->end.seen) {
        n->end.first_ns = now;
        n->end.seen = 1;
    }
    n->end.last_ns = now;
    memset(&s, 0, sizeof s);
    s.stamp_ns = t;
    s.sprung_accel = (psr_real)a;
    s.has_actuator = has;
    if (has) {
        s.suspension_travel = (psr_real)reading[0];
        s.travel_rate = (psr_real)reading[1];
        s.actuator_force = (psr_real)reading[2];
    }
    if (ecu_valve_drives(&n->valve)) {
        psr_ecu_step(&n->st, &s, now, &cmd);
    } else {  /* inactive: judged and watched, the law not run (activate starts it fresh) */
        psr_ecu_judge(&n->st, &s, now, &cmd);
    }
    zero_command(n, &cmd, now);
    if (cmd.resumed && was_failsafe) {
        LOG_INFO("sprung_accel back: control resumes from a reset integrator");
        publish_diagnostics(n);
    }
    if (!cmd.answer) {
        return;  /* never answered twice, never out of order */
    }
    u = (double)cmd.u;
    if (ecu_valve_drives(&n->valve) && !isfinite(u)) {
        on_fault(n, u);  /* the valve must not follow it */
        return;
    }
    u = ecu_valve_answer(&n->valve, cmd.stamp_ns, u, now);  /* 0 V unless active */
    if (n->await_readers) {
        wait_for_valve_readers(n);
    }
    publish_valve(n, cmd.stamp_ns, u);
}

static void answer_pairs(ecu_node *n, const ecu_pair *pairs, size_t count) {
    size_t i;
    for (i = 0; i < count; i++) {
        answer(n, pairs[i].t, pairs[i].accel, pairs[i].has_reading, pairs[i].reading);
    }
}

static int take(rcl_subscription_t *sub, rcl_serialized_message_t *buf) {
    rmw_message_info_t info = rmw_get_zero_initialized_message_info();
    rcl_ret_t ret = rcl_take_serialized_message(sub, buf, &info, NULL);
    if (ret == RCL_RET_OK) {
        return 1;
    }
    if (ret != RCL_RET_SUBSCRIPTION_TAKE_FAILED) {
        LOG_WARN("take failed: %s", rcl_get_error_string().str);
    }
    rcl_reset_error();
    return 0;
}

static void on_actuator(ecu_node *n) {
    int32_t sec;
    uint32_t nsec;
    double heads[3];
    int has[3];
    ecu_wire_error err;
    ecu_pair out[ECU_PAIR_BUFFER];
    size_t count;
    if (ecu_decode_joint_state_heads(n->buf.buffer, n->buf.buffer_length, &sec, &nsec, heads,
                                     has, &err) != 0) {
        if (n->undecodable_act++ == 0) {
            LOG_WARN("actuator_state: undecodable sample refused (%s)", err.text);
        }
        return;
    }
    if (!has[0] || !has[1] || !has[2]) {  /* not the plant's layout */
        n->layout_rejected++;
        return;
    }
    count = ecu_pairing_reading(&n->pairs, (int64_t)sec * 1000000000LL + nsec, heads, out,
                                ECU_PAIR_BUFFER);
    answer_pairs(n, out, count);
}

static void drain_actuator(ecu_node *n) {
    while (n->have_act && take(&n->act_sub, &n->buf)) {
        on_actuator(n);
    }
}

static void on_accel(ecu_node *n) {
    int32_t sec;
    uint32_t nsec;
    double a;
    int64_t t;
    ecu_wire_error err;
    ecu_pair out[ECU_PAIR_BUFFER];
    size_t count;
    static const double none[3] = {0.0, 0.0, 0.0};
    if (ecu_decode_imu(n->buf.buffer, n->buf.buffer_length, &sec, &nsec, &a, &err) != 0) {
        if (n->undecodable_accel++ == 0) {
            LOG_WARN("sprung_accel: undecodable sample refused (%s)", err.text);
        }
        return;
    }
    t = (int64_t)sec * 1000000000LL + nsec;
    if (!n->realtime && t > n->sim_now_ns) {
        n->sim_now_ns = t;  /* lockstep's sim time: the newest sample (see now_ns) */
    }
    if (!n->pairing) {
        answer(n, t, a, 0, none);
        return;
    }
    if (!n->pairs.exact) {
        drain_actuator(n);  /* realtime: what came meanwhile is sample k's own (decoded: buf is free) */
    }
    count = ecu_pairing_sample(&n->pairs, t, a, out, ECU_PAIR_BUFFER);
    answer_pairs(n, out, count);
}

static void watch(ecu_node *n) {
    psr_ecu_command cmd;
    int64_t now;
    if (!n->judged) {
        return;
    }
    now = now_ns(n);
    psr_ecu_poll(&n->st, now, &cmd);
    zero_command(n, &cmd, now);
}

/* -- managed (docs/NODES.md "Lifecycle"; the rules: managed.c, the machine: lifecycle.c) -- */

static rmw_qos_profile_t samples_qos(size_t depth);
static void log_gains(const ecu_node *n, const char *what);

static void publish_zero(ecu_node *n, ecu_zero z) {
    if (z.zero && n->have_pub) {
        publish_valve(n, z.stamp_ns, 0.0);
        n->lc_zero_commands++;
    }
}

/* inactive without samples: the held 0 V every failsafe_period */
static void hold_zero(ecu_node *n) {
    if (n->have_pub) {
        publish_zero(n, ecu_valve_poll(&n->valve, now_ns(n)));
    }
}

/* the law's parameters as they are now (set while unconfigured): psr_ecu's */
static void law_params(const ecu_node *n, psr_ecu_params *p) {
    psr_ecu_params_default(p);
    p->gains = n->set.gains;
    p->dt = n->set.dt;
    p->max_abs_accel = n->set.max_abs_accel;
    p->stale_ticks = n->set.stale_ticks;
    p->failsafe_period = n->set.failsafe_period;
    p->judged = n->judged;
}

static ecu_lc_return lc_configure(void *user) {
    ecu_node *n = user;
    psr_ecu_params p;
    psr_ecu_error err;
    rcl_publisher_options_t po = rcl_publisher_get_default_options();
    char msg[300];
    if (n->start_error[0]) {
        LOG_ERROR("configure refused: %s", n->start_error);
        return ECU_LC_FAILURE;
    }
    law_params(n, &p);
    if (psr_ecu_check_gains(&p.gains, &err) != PSR_ECU_OK) {
        ecu_gains_message(&err, &p.gains, msg, sizeof msg);
        LOG_ERROR("configure refused: %s", msg);
        return ECU_LC_FAILURE;
    }
    if (psr_ecu_init(&n->st, &p, &err) != PSR_ECU_OK) {
        LOG_ERROR("configure refused: %s: %s refused by psr_ecu", psr_ecu_status_param(err.status),
                  psr_ecu_status_range(err.status));
        return ECU_LC_FAILURE;
    }
    n->pairing = psr_ecu_law_needs_actuator_state(n->set.gains.law);
    ecu_pairing_init(&n->pairs, strcmp(n->set.actuator_pairing, "exact") == 0
                     || (strcmp(n->set.actuator_pairing, "auto") == 0 && !n->realtime),
                     n->dt_ns, n->set.actuator_max_age_ticks);
    n->pub = rcl_get_zero_initialized_publisher();
    po.qos = samples_qos(SAMPLES_DEPTH);
    if (rcl_publisher_init(&n->pub, &n->node, ROSIDL_GET_MSG_TYPE_SUPPORT(sensor_msgs, msg, JointState),
                           "valve_voltage", &po) != RCL_RET_OK) {
        LOG_ERROR("configure refused: cannot create the valve_voltage publisher: %s",
                  rcl_get_error_string().str);
        rcl_reset_error();
        return ECU_LC_FAILURE;
    }
    n->have_pub = 1;
    n->await_readers = n->realtime ? 0 : n->set.wait_valve_subscribers;
    if (n->await_readers < 0) {
        n->await_readers = n->integrated ? 1 : 0;
    }
    n->release = 0;
    ecu_valve_configure(&n->valve);
    LOG_INFO("input guard: |a| <= %g m/s^2, stale after %lld ticks%s", n->set.max_abs_accel,
             (long long)n->set.stale_ticks,
             n->judged ? "" : " (not judged: a lockstep plant that is not integrated does not "
                              "wait for this controller)");
    if (!n->integrated) {
        LOG_INFO("configuration %s: the plant ignores valve_voltage", n->set.configuration);
    }
    log_gains(n, "configured, inactive (valve 0 V): gains");
    return ECU_LC_SUCCESS;
}

static ecu_lc_return lc_activate(void *user) {
    ecu_node *n = user;
    psr_ecu_law_reset(&n->st);  /* engage from a reset state: integrators, filters */
    ecu_valve_activate(&n->valve);
    LOG_INFO("active: the law drives the valve (from a reset state)");
    publish_diagnostics(n);
    return ECU_LC_SUCCESS;
}

static ecu_lc_return lc_deactivate(void *user) {
    ecu_node *n = user;
    publish_zero(n, ecu_valve_deactivate(&n->valve, now_ns(n)));  /* before the reply */
    psr_ecu_law_reset(&n->st);
    if (n->fault[0]) {
        return ECU_LC_ERROR;  /* an error while active leaves through here */
    }
    LOG_INFO("inactive: valve 0 V, held until activated");
    publish_diagnostics(n);
    return ECU_LC_SUCCESS;
}

/* the run settings' consequences: realtime, integrated, judged */
static void derive_settings(ecu_node *n) {
    n->realtime = strcmp(n->set.mode, "realtime") == 0;
    n->integrated = strcmp(n->set.configuration, "integrated") == 0;
    /* lockstep judges staleness in sim time, and only an integrated plant waits for us */
    n->judged = n->realtime || n->integrated;
}

/* A start value refused with autostart false: kept for configure to refuse with; the node
   comes up unconfigured on the defaults (nothing given applied), autostart false. */
static void refuse_start(ecu_node *n, const char *why) {
    snprintf(n->start_error, sizeof n->start_error, "%s", why);
    ecu_settings_default(&n->set);
    n->set.autostart = 0;
    derive_settings(n);
}

/* the publisher now (its 0 V acknowledged first); the inputs once the loop is out */
static void unconfigure(ecu_node *n) {
    if (n->have_pub) {
        if (rcl_publisher_wait_for_all_acked(&n->pub, RCL_S_TO_NS(1)) != RCL_RET_OK) {
            rcl_reset_error();
        }
        CHECKED(rcl_publisher_fini(&n->pub, &n->node));
        n->have_pub = 0;
    }
    n->release = 1;
}

static ecu_lc_return lc_cleanup(void *user) {
    ecu_node *n = user;
    ecu_valve_cleanup(&n->valve);
    unconfigure(n);
    LOG_INFO("unconfigured: valve publisher and inputs released");
    return ECU_LC_SUCCESS;
}

static ecu_lc_return lc_error(void *user) {
    ecu_node *n = user;
    publish_zero(n, ecu_valve_error(&n->valve, now_ns(n)));
    LOG_ERROR("error processing (%s): valve 0 V; unconfigured, configure to start again",
              n->fault[0] ? n->fault : "a transition failed");
    n->fault[0] = '\0';
    unconfigure(n);
    publish_diagnostics(n);
    return ECU_LC_SUCCESS;
}

static ecu_lc_return lc_shutdown(void *user) {
    ecu_node *n = user;
    publish_zero(n, ecu_valve_shutdown(&n->valve, now_ns(n)));
    n->done = 1;
    return ECU_LC_SUCCESS;
}

/* an error while active (a non-finite law output): 0 V, deactivate -> error processing */
static void on_fault(ecu_node *n, double u) {
    snprintf(n->fault, sizeof n->fault, "ArithmeticError: the law's output is %s V",
             isnan(u) ? "nan" : (u > 0 ? "inf" : "-inf"));
    LOG_ERROR("error while active: %s", n->fault);
    (void)ecu_lifecycle_change(&n->lc, "deactivate");
}

static int init_lifecycle(ecu_node *n) {
    ecu_lc_callbacks cb;
    memset(&cb, 0, sizeof cb);
    cb.on_configure = lc_configure;
    cb.on_activate = lc_activate;
    cb.on_deactivate = lc_deactivate;
    cb.on_cleanup = lc_cleanup;
    cb.on_error = lc_error;
    cb.on_shutdown = lc_shutdown;
    cb.user = n;
    ecu_valve_init(&n->valve, n->dt_ns, (int64_t)llround(n->set.failsafe_period * 1e9));
    return ecu_lifecycle_init(&n->lc, &n->node, &n->alloc, &cb);
}

/* autostart: configure, then activate, as a lifecycle manager would; 0, or -1 (logged) */
static int autostart(ecu_node *n) {
    const char *failed = !ecu_lifecycle_change(&n->lc, "configure") ? "configure"
        : !ecu_lifecycle_change(&n->lc, "activate") ? "activate" : NULL;
    if (failed == NULL) {
        return 0;
    }
    LOG_ERROR("autostart: %s failed (state %s)", failed, ecu_lifecycle_state_label(&n->lc));
    return -1;
}

static void close_inputs(ecu_node *n) {
    if (n->have_accel) {
        CHECKED(rcl_subscription_fini(&n->accel_sub, &n->node));
        n->have_accel = 0;
    }
    if (n->have_act) {
        CHECKED(rcl_subscription_fini(&n->act_sub, &n->node));
        n->have_act = 0;
    }
    n->release = 0;
}

/* -- parameters -------------------------------------------------------------------- */

/* rcl's params for node names that match ours (the wildcard section, "pi_controller", "/ns/pi_*") */
static int node_matches(const char *pattern, const char *fqn) {
    char full[512];
    if (strcmp(pattern, "/**") == 0 || strcmp(pattern, "**") == 0) {
        return 1;
    }
    snprintf(full, sizeof full, "%s%s", pattern[0] == '/' ? "" : "/", pattern);
    return fnmatch(full, fqn, 0) == 0;
}

static void array_text(const rcl_variant_t *v, char *out, size_t size) {
    size_t i, used;
    snprintf(out, size, "[");
    if (v->string_array_value != NULL) {
        for (i = 0; i < v->string_array_value->size; i++) {
            used = strlen(out);
            snprintf(out + used, size - used, "%s'%s'", i ? ", " : "", v->string_array_value->data[i]);
        }
    } else if (v->double_array_value != NULL) {
        for (i = 0; i < v->double_array_value->size; i++) {
            char r[40];
            ecu_repr_double(v->double_array_value->values[i], r, sizeof r);
            used = strlen(out);
            snprintf(out + used, size - used, "%s%s", i ? ", " : "", r);
        }
    } else if (v->integer_array_value != NULL) {
        for (i = 0; i < v->integer_array_value->size; i++) {
            used = strlen(out);
            snprintf(out + used, size - used, "%s%lld", i ? ", " : "",
                     (long long)v->integer_array_value->values[i]);
        }
    }
    used = strlen(out);
    snprintf(out + used, size - used, "]");
}

/* The overrides applied and validated (0), else -1 and msg; *autostart_off: autostart was
   given, as a bool, false (the last value in rcl's order), whatever else was refused */
static int load_settings(ecu_node *n, char *msg, size_t size, int *autostart_off) {
    rcl_params_t *params = NULL;
    ecu_value *values = NULL;
    char (*texts)[256] = NULL;
    size_t count = 0, total = 0, i, j;
    int rc;
    const char *fqn = rcl_node_get_fully_qualified_name(&n->node);
    *autostart_off = 0;
    if (rcl_arguments_get_param_overrides(&n->context.global_arguments, &params) != RCL_RET_OK) {
        snprintf(msg, size, "cannot read the parameter overrides: %.300s", rcl_get_error_string().str);
        rcl_reset_error();
        return -1;
    }
    ecu_settings_default(&n->set);
    if (params == NULL) {
        return ecu_settings_apply(&n->set, NULL, 0, n->name, msg, size);
    }
    for (i = 0; i < params->num_nodes; i++) {
        total += params->params[i].num_params;
    }
    values = calloc(total ? total : 1, sizeof *values);
    texts = calloc(total ? total : 1, sizeof *texts);
    if (values == NULL || texts == NULL) {
        free(values);
        free(texts);
        rcl_yaml_node_struct_fini(params);
        snprintf(msg, size, "out of memory reading parameters");
        return -1;
    }
    for (i = 0; i < params->num_nodes; i++) {  /* in rcl's order: a later section wins */
        const rcl_node_params_t *np = &params->params[i];
        if (!node_matches(params->node_names[i], fqn)) {
            continue;
        }
        for (j = 0; j < np->num_params; j++) {
            const rcl_variant_t *v = &np->parameter_values[j];
            ecu_value *e = &values[count];
            e->name = np->parameter_names[j];
            if (v->bool_value != NULL) {
                e->kind = ECU_V_BOOL;
                e->b = *v->bool_value;
            } else if (v->integer_value != NULL) {
                e->kind = ECU_V_INT;
                e->i = *v->integer_value;
            } else if (v->double_value != NULL) {
                e->kind = ECU_V_DOUBLE;
                e->d = *v->double_value;
            } else if (v->string_value != NULL) {
                e->kind = ECU_V_STRING;
                e->s = v->string_value;
            } else {
                array_text(v, texts[count], sizeof texts[count]);
                e->kind = ECU_V_ARRAY;
                e->s = texts[count];
            }
            if (strcmp(e->name, "autostart") == 0) {
                *autostart_off = e->kind == ECU_V_BOOL && !e->b;
            }
            count++;
        }
    }
    rc = ecu_settings_apply(&n->set, values, count, n->name, msg, size);
    free(values);
    free(texts);
    rcl_yaml_node_struct_fini(params);
    return rc;
}

/* -- parameter services: ~/set_parameters (the gains, in flight), ~/get_parameters ----- */

static void log_gains(const ecu_node *n, const char *what);

/* Unconfigured: a controller.* value is checked on its own (its range; the law's name)
   and kept; the combination (u_min below u_max) is configure's to judge. */
static void set_unconfigured(ecu_node *n, const char *name,
                             const rcl_interfaces__msg__ParameterValue *v, char *reason,
                             size_t size) {
    psr_ecu_gains g = n->set.gains;
    psr_ecu_error err;
    double x;
    if (strcmp(name, "controller.law") == 0) {
        if (v->type != rcl_interfaces__msg__ParameterType__PARAMETER_STRING
            || psr_ecu_law_parse(v->string_value.data, &g.law) != PSR_ECU_OK) {
            snprintf(reason, size, "controller.law: %s is not one of pi, pi_ride_height, skyhook",
                     v->type == rcl_interfaces__msg__ParameterType__PARAMETER_STRING
                     ? v->string_value.data : "a non-string");
            return;
        }
        n->set.gains = g;
        return;
    }
    if (v->type == rcl_interfaces__msg__ParameterType__PARAMETER_DOUBLE) {
        x = v->double_value;
    } else if (v->type == rcl_interfaces__msg__ParameterType__PARAMETER_INTEGER) {
        x = (double)v->integer_value;
    } else {
        snprintf(reason, size, "Wrong parameter type, parameter {%s} is of type {double}", name);
        return;
    }
    ecu_gains_set_field(&g, name + 11, x);
    if (psr_ecu_check_gains(&g, &err) != PSR_ECU_OK && err.reason != PSR_ECU_REASON_NOT_BELOW
        && strcmp(psr_ecu_status_param(err.status), name) == 0) {
        char msg[300];
        ecu_gains_message(&err, &g, msg, sizeof msg);
        snprintf(reason, size, "Parameter %s out of range: %s", name, msg);
        return;
    }
    n->set.gains = g;
}

/* the value of a declared parameter (-1: none); a refused start declares only autostart */
static int declared_value(const ecu_node *n, const char *name, ecu_value *out) {
    if (n->start_error[0] && strcmp(name, "autostart") != 0) {
        return -1;
    }
    return ecu_settings_get(&n->set, name, out);
}

/* one parameter of a set_parameters request: "" when applied, else the reason */
static void set_one(ecu_node *n, const rcl_interfaces__msg__Parameter *p, char *reason,
                    size_t size) {
    const char *name = p->name.data != NULL ? p->name.data : "";
    const rcl_interfaces__msg__ParameterValue *v = &p->value;
    psr_ecu_gains g = n->set.gains;
    psr_ecu_error err;
    ecu_value known;
    double x;
    reason[0] = '\0';
    if (declared_value(n, name, &known) != 0) {
        snprintf(reason, size, "parameter '%s' is not declared", name);
        return;
    }
    if (strncmp(name, "controller.", 11) != 0) {
        snprintf(reason, size, "Trying to set a read-only parameter: %s.", name);
        return;
    }
    if (!ecu_valve_configured(&n->valve)) {  /* unconfigured: configure validates them all */
        set_unconfigured(n, name, v, reason, size);
        return;
    }
    if (strcmp(name, "controller.law") == 0) {
        snprintf(reason, size, "controller.law: the law cannot change in flight");
        return;
    }
    if (v->type == rcl_interfaces__msg__ParameterType__PARAMETER_DOUBLE) {
        x = v->double_value;
    } else if (v->type == rcl_interfaces__msg__ParameterType__PARAMETER_INTEGER) {
        x = (double)v->integer_value;  /* an integer for a double is promoted */
    } else {
        snprintf(reason, size, "Wrong parameter type, parameter {%s} is of type {double}", name);
        return;
    }
    ecu_gains_set_field(&g, name + 11, x);
    if (psr_ecu_set_gains(&n->st, &g, &err) != PSR_ECU_OK) {  /* the integrals are kept */
        char msg[300];
        ecu_gains_message(&err, &g, msg, sizeof msg);
        if (err.reason == PSR_ECU_REASON_OUTSIDE) {
            snprintf(reason, size, "Parameter %s out of range: %s", name, msg);
        } else {
            snprintf(reason, size, "%s", msg);
        }
        return;
    }
    n->set.gains = g;
    log_gains(n, "gains changed");
}

static void serve_set(ecu_node *n) {
    rcl_interfaces__srv__SetParameters_Request req;
    rcl_interfaces__srv__SetParameters_Response resp;
    rmw_request_id_t id;
    size_t i;
    for (;;) {
        rcl_interfaces__srv__SetParameters_Request__init(&req);
        if (rcl_take_request(&n->set_srv, &id, &req) != RCL_RET_OK) {
            rcl_reset_error();
            rcl_interfaces__srv__SetParameters_Request__fini(&req);
            return;
        }
        rcl_interfaces__srv__SetParameters_Response__init(&resp);
        rcl_interfaces__msg__SetParametersResult__Sequence__init(&resp.results, req.parameters.size);
        for (i = 0; i < req.parameters.size; i++) {
            char reason[400];
            set_one(n, &req.parameters.data[i], reason, sizeof reason);
            resp.results.data[i].successful = reason[0] == '\0';
            rosidl_runtime_c__String__assign(&resp.results.data[i].reason, reason);
        }
        CHECKED(rcl_send_response(&n->set_srv, &id, &resp));
        rcl_interfaces__srv__SetParameters_Response__fini(&resp);
        rcl_interfaces__srv__SetParameters_Request__fini(&req);
    }
}

static void serve_get(ecu_node *n) {
    rcl_interfaces__srv__GetParameters_Request req;
    rcl_interfaces__srv__GetParameters_Response resp;
    rmw_request_id_t id;
    size_t i;
    for (;;) {
        rcl_interfaces__srv__GetParameters_Request__init(&req);
        if (rcl_take_request(&n->get_srv, &id, &req) != RCL_RET_OK) {
            rcl_reset_error();
            rcl_interfaces__srv__GetParameters_Request__fini(&req);
            return;
        }
        rcl_interfaces__srv__GetParameters_Response__init(&resp);
        rcl_interfaces__msg__ParameterValue__Sequence__init(&resp.values, req.names.size);
        for (i = 0; i < req.names.size; i++) {
            rcl_interfaces__msg__ParameterValue *out = &resp.values.data[i];
            ecu_value v;
            if (declared_value(n, req.names.data[i].data, &v) != 0) {
                continue;  /* PARAMETER_NOT_SET, as rclpy answers an undeclared name */
            }
            if (v.kind == ECU_V_DOUBLE) {
                out->type = rcl_interfaces__msg__ParameterType__PARAMETER_DOUBLE;
                out->double_value = v.d;
            } else if (v.kind == ECU_V_INT) {
                out->type = rcl_interfaces__msg__ParameterType__PARAMETER_INTEGER;
                out->integer_value = v.i;
            } else if (v.kind == ECU_V_BOOL) {
                out->type = rcl_interfaces__msg__ParameterType__PARAMETER_BOOL;
                out->bool_value = v.b != 0;
            } else {
                out->type = rcl_interfaces__msg__ParameterType__PARAMETER_STRING;
                rosidl_runtime_c__String__assign(&out->string_value, v.s);
            }
        }
        CHECKED(rcl_send_response(&n->get_srv, &id, &resp));
        rcl_interfaces__srv__GetParameters_Response__fini(&resp);
        rcl_interfaces__srv__GetParameters_Request__fini(&req);
    }
}

static void serve_parameters(ecu_node *n) {
    if (n->have_set) {
        serve_set(n);
    }
    if (n->have_get) {
        serve_get(n);
    }
}

static int open_services(ecu_node *n) {
    rcl_service_options_t so = rcl_service_get_default_options();
    n->set_srv = rcl_get_zero_initialized_service();
    n->get_srv = rcl_get_zero_initialized_service();
    if (rcl_service_init(&n->set_srv, &n->node,
                         ROSIDL_GET_SRV_TYPE_SUPPORT(rcl_interfaces, srv, SetParameters),
                         "~/set_parameters", &so) != RCL_RET_OK) {
        return -1;
    }
    n->have_set = 1;
    if (rcl_service_init(&n->get_srv, &n->node,
                         ROSIDL_GET_SRV_TYPE_SUPPORT(rcl_interfaces, srv, GetParameters),
                         "~/get_parameters", &so) != RCL_RET_OK) {
        return -1;
    }
    n->have_get = 1;
    return 0;
}

/* -- set-up and the loop ----------------------------------------------------------- */

static rmw_qos_profile_t samples_qos(size_t depth) {
    rmw_qos_profile_t q = rmw_qos_profile_default;
    q.reliability = RMW_QOS_POLICY_RELIABILITY_RELIABLE;
    q.history = RMW_QOS_POLICY_HISTORY_KEEP_LAST;
    q.depth = depth;
    q.durability = RMW_QOS_POLICY_DURABILITY_VOLATILE;
    return q;
}

static int subscribe(ecu_node *n, rcl_subscription_t *sub, const rosidl_message_type_support_t *ts,
                     const char *topic, rmw_qos_profile_t qos) {
    rcl_subscription_options_t o = rcl_subscription_get_default_options();
    *sub = rcl_get_zero_initialized_subscription();
    o.qos = qos;
    if (rcl_subscription_init(sub, &n->node, ts, topic, &o) != RCL_RET_OK) {
        LOG_ERROR("cannot subscribe %s: %s", topic, rcl_get_error_string().str);
        rcl_reset_error();
        return -1;
    }
    return 0;
}

/* Lockstep: subscribe only once each topic has a publisher (a reader matched late
   drops what the writer sent before, SuspensionNode.open_sample_inputs). 0, or -1
   when stopped. */
static int wait_for_publishers(ecu_node *n) {
    const char *topics[2] = {"sprung_accel", "actuator_state"};
    char *resolved[2] = {NULL, NULL};
    char logged[600] = "";
    size_t k, nt = n->pairing ? 2u : 1u;
    int rc = -1;
    for (k = 0; k < nt; k++) {
        if (rcl_node_resolve_name(&n->node, topics[k], n->alloc, false, false, &resolved[k])
            != RCL_RET_OK) {
            LOG_ERROR("cannot resolve %s: %s", topics[k], rcl_get_error_string().str);
            rcl_reset_error();
            goto out;
        }
    }
    while (!g_stop && !n->done && ecu_valve_configured(&n->valve)) {
        char missing[600] = "";
        for (k = 0; k < nt; k++) {
            size_t count = 0;
            if (rcl_count_publishers(&n->node, resolved[k], &count) != RCL_RET_OK) {
                rcl_reset_error();
            }
            if (count < 1u) {
                size_t used = strlen(missing);
                snprintf(missing + used, sizeof missing - used, "%s%s", used ? ", " : "",
                         resolved[k]);
            }
        }
        if (!missing[0]) {
            rc = 0;
            break;
        }
        if (strcmp(missing, logged) != 0) {
            LOG_INFO("lockstep: waiting for a publisher on %s before subscribing", missing);
            snprintf(logged, sizeof logged, "%s", missing);
        }
        maybe_diagnostics(n);  /* /diagnostics and the parameters keep being served */
        serve_parameters(n);
        ecu_lifecycle_serve(&n->lc);  /* activate comes while the plant is not up yet */
        sleep_ns(20000000);
    }
out:
    for (k = 0; k < nt; k++) {
        if (resolved[k] != NULL) {
            n->alloc.deallocate(resolved[k], n->alloc.state);
        }
    }
    return rc;
}

static int open_inputs(ecu_node *n) {
    const rosidl_message_type_support_t *imu =
        ROSIDL_GET_MSG_TYPE_SUPPORT(sensor_msgs, msg, Imu);
    const rosidl_message_type_support_t *js =
        ROSIDL_GET_MSG_TYPE_SUPPORT(sensor_msgs, msg, JointState);
    size_t depth = SAMPLES_DEPTH;
    if (!n->realtime) {
        if (wait_for_publishers(n) != 0) {
            return -1;
        }
        /* the reader's history holds the whole run (lockstep_reader_qos) */
        if ((size_t)n->n_steps + 1u > depth) {
            depth = (size_t)n->n_steps + 1u;
        }
    }
    if (subscribe(n, &n->accel_sub, imu, "sprung_accel", samples_qos(depth)) != 0) {
        return -1;
    }
    n->have_accel = 1;
    if (n->pairing) {
        if (subscribe(n, &n->act_sub, js, "actuator_state", samples_qos(depth)) != 0) {
            return -1;
        }
        n->have_act = 1;
    }
    return 0;
}

static void log_gains(const ecu_node *n, const char *what) {
    const psr_ecu_gains *g = &n->set.gains;
    char extra[128] = "";
    if (g->law != PSR_ECU_LAW_PI) {
        snprintf(extra, sizeof extra, ", height_gain=%g V/m, height_Ti=%g s", g->height_gain,
                 g->height_Ti);
    }
    LOG_INFO("%s: law %s, kp=%g V/(m/s^2), Ti=%g s, Td=%g s, a_ref=%g%s, u in [%g, %g] V%s", what,
             psr_ecu_law_name(g->law), g->kp, g->Ti, g->Td, g->a_ref, extra, g->u_min, g->u_max,
             n->pairing ? " (with actuator_state)" : "");
}

/* Until stopped, or (configured) the inputs must be opened, or (cleanup, error) closed. */
static void spin(ecu_node *n) {
    rcl_wait_set_t ws = rcl_get_zero_initialized_wait_set();
    size_t nsubs = 2u;
    size_t nsrv = (size_t)(n->have_set + n->have_get) + ECU_LC_SERVICES;
    if (rcl_wait_set_init(&ws, nsubs, 0, 0, 0, nsrv, 0, &n->context, n->alloc) != RCL_RET_OK) {
        LOG_ERROR("wait set: %s", rcl_get_error_string().str);
        rcl_reset_error();
        n->exit_code = EXIT_ERROR;
        return;
    }
    while (!g_stop && !n->done && !n->release
           && !(ecu_valve_configured(&n->valve) && !n->have_accel)) {
        int64_t timeout = MAX_POLL_NS, deadline, hold;
        rcl_ret_t ret;
        char why[200];
        int due = n->realtime && ecu_valve_configured(&n->valve)
            && psr_ecu_next_deadline_ns(&n->st, &deadline);
        if (n->realtime && ecu_valve_next_deadline_ns(&n->valve, &hold)) {
            deadline = due && deadline < hold ? deadline : hold;  /* the inactive hold too */
            due = 1;
        }
        if (due) {
            /* wake at the watchdog's deadline: a trip is on time */
            int64_t left = deadline - mono_ns();
            timeout = left < 0 ? 0 : (left < MAX_POLL_NS ? left : MAX_POLL_NS);
        }
        CHECKED(rcl_wait_set_clear(&ws));
        if (n->have_act) {  /* realtime: actuator_state first, when both are ready */
            CHECKED(rcl_wait_set_add_subscription(&ws, &n->act_sub, NULL));
        }
        if (n->have_accel) {
            CHECKED(rcl_wait_set_add_subscription(&ws, &n->accel_sub, NULL));
        }
        if (n->have_set) {
            CHECKED(rcl_wait_set_add_service(&ws, &n->set_srv, NULL));
        }
        if (n->have_get) {
            CHECKED(rcl_wait_set_add_service(&ws, &n->get_srv, NULL));
        }
        ecu_lifecycle_add_to_wait_set(&n->lc, &ws);
        ret = rcl_wait(&ws, timeout);
        if (ret != RCL_RET_OK && ret != RCL_RET_TIMEOUT) {
            LOG_ERROR("wait: %s", rcl_get_error_string().str);
            rcl_reset_error();
            n->exit_code = EXIT_ERROR;
            break;
        }
        rcl_reset_error();
        if (n->have_act && !n->pairs.exact) {
            drain_actuator(n);
        }
        while (n->have_accel && !g_stop && take(&n->accel_sub, &n->buf)) {
            on_accel(n);
        }
        if (n->have_act && n->pairs.exact) {
            drain_actuator(n);
        }
        /* after every wake-up: the watchdog first, the inactive hold, the rig mode's end */
        if (ecu_valve_configured(&n->valve)) {
            watch(n);
            hold_zero(n);
        }
        if (n->end.start_timeout_ns || n->end.idle_timeout_ns) {
            int64_t t = mono_ns();
            if (run_end_check(&n->end, t, why, sizeof why)) {
                LOG_INFO("ending: %s", why);
                n->done = 1;
            }
        }
        maybe_diagnostics(n);
        serve_parameters(n);  /* after the answers: a request never delays one */
        ecu_lifecycle_serve(&n->lc);
    }
    CHECKED(rcl_wait_set_fini(&ws));
}

static void on_shutdown(ecu_node *n) {
    psr_ecu_counters c;
    rcl_ret_t acked;
    char tail[256] = "";
    int64_t stamp;
    if (!n->have_pub) {
        psr_ecu_get_counters(&n->st, &c);
        LOG_INFO("%s: no valve publisher, nothing to send; answered %llu samples",
                 ecu_lifecycle_state_label(&n->lc), (unsigned long long)c.answered);
        return;
    }
    stamp = psr_ecu_shutdown(&n->st, now_ns(n));
    publish_valve(n, stamp, 0.0);
    acked = rcl_publisher_wait_for_all_acked(&n->pub, RCL_S_TO_NS(1));
    rcl_reset_error();
    psr_ecu_get_counters(&n->st, &c);
    if (n->pairing) {
        snprintf(tail, sizeof tail, "; unpaired sprung_accel %llu, actuator_state %llu; "
                 "actuator_state paired (%s) 0/1/2/3+ ticks old: %llu/%llu/%llu/%llu",
                 (unsigned long long)n->pairs.unpaired_accel,
                 (unsigned long long)n->pairs.unpaired_actuator,
                 n->pairs.exact ? "exact" : "newest",
                 (unsigned long long)n->pairs.age_counts[0], (unsigned long long)n->pairs.age_counts[1],
                 (unsigned long long)n->pairs.age_counts[2], (unsigned long long)n->pairs.age_counts[3]);
    }
    LOG_INFO("final command 0 V sent%s; summary: answered %llu samples, rejected %llu "
             "(non-finite %llu, out of range %llu, duplicate %llu, out of order %llu), held %llu, "
             "stale %llu time(s), saturated %llu; published %llu valve commands (%llu of them 0 V "
             "fail-safe/final)%s",
             acked == RCL_RET_OK ? "" : " (not acknowledged within 1 s)",
             (unsigned long long)c.answered, (unsigned long long)rejected_total(&c),
             (unsigned long long)c.verdicts[PSR_ECU_NON_FINITE],
             (unsigned long long)c.verdicts[PSR_ECU_OUT_OF_RANGE],
             (unsigned long long)c.verdicts[PSR_ECU_DUPLICATE],
             (unsigned long long)c.verdicts[PSR_ECU_OUT_OF_ORDER], (unsigned long long)c.held,
             (unsigned long long)(n->judged ? c.trips : 0), (unsigned long long)c.saturated,
             (unsigned long long)(c.answered + c.zero_commands + n->lc_zero_commands),
             (unsigned long long)(c.zero_commands + n->lc_zero_commands), tail);
}

/* -- the params files before rcl (pi_controller's run_node reads them first) ---------- */

/* a readable params file's autostart for this node: its wildcard section, then its node section
   (the later wins, as process.autostart_off_in); -1: not given (or not YAML) */
static int file_autostart(const char *path, rcl_allocator_t alloc) {
    static const char *const SECTIONS[] = {"/**", DEFAULT_NODE, "/" DEFAULT_NODE};
    rcl_params_t *params = rcl_yaml_node_struct_init(alloc);
    int given = -1;
    size_t i, j, k;
    if (params == NULL) {
        return -1;
    }
    if (rcl_parse_yaml_file(path, params)) {  /* (rcl_yaml_node_struct_get adds what it misses) */
        for (i = 0; i < sizeof SECTIONS / sizeof SECTIONS[0]; i++) {
            for (j = 0; j < params->num_nodes; j++) {
                const rcl_node_params_t *np = &params->params[j];
                if (strcmp(params->node_names[j], SECTIONS[i]) != 0) {
                    continue;
                }
                for (k = 0; k < np->num_params; k++) {
                    const rcl_variant_t *v = &np->parameter_values[k];
                    if (strcmp(np->parameter_names[k], "autostart") == 0) {
                        given = v->bool_value != NULL && !*v->bool_value ? 0 : 1;
                    }
                }
            }
        }
    }
    rcl_yaml_node_struct_fini(params);
    rcutils_reset_error();
    return given;
}

static int readable(const char *path, int *why) {
    char byte;
    int fd = open(path, O_RDONLY);
    if (fd < 0 || read(fd, &byte, 1) < 0) {  /* a folder opens, and cannot be read */
        *why = errno;
        if (fd >= 0) {
            close(fd);
        }
        return 0;
    }
    close(fd);
    return 1;
}

/* A --params-file that cannot be read, with autostart not given false (-p, or a readable
   file): pi_controller's one line ("config file 'F': cannot read: ..."), exit 1; 0 if
   none (given false: left to rcl, which refuses it, exit 2, as pi_controller's rclpy.init) */
static int unreadable_params_file(int argc, char **argv, char *msg, size_t size) {
    const char *bad = NULL;
    int i, ros = 0, why = 0, off = -1, file_off = 0;
    for (i = 1; i < argc && bad == NULL; i++) {
        if (strcmp(argv[i], "--ros-args") == 0) {
            ros = 1;
        } else if (strcmp(argv[i], "--") == 0) {
            ros = 0;
        } else if (ros && strcmp(argv[i], "--params-file") == 0 && i + 1 < argc
                   && !readable(argv[i + 1], &why)) {
            bad = argv[i + 1];
        }
    }
    if (bad == NULL) {
        return 0;
    }
    for (i = 1, ros = 0; i < argc; i++) {
        if (strcmp(argv[i], "--ros-args") == 0) {
            ros = 1;
        } else if (strcmp(argv[i], "--") == 0) {
            ros = 0;
        } else if (ros && i + 1 < argc && strcmp(argv[i], "-p") == 0 && off < 0) {
            const char *rule = argv[i + 1], *value = strstr(rule, ":=");
            size_t len = value != NULL ? (size_t)(value - rule) : strlen(rule);
            if ((len == 9 && strncmp(rule, "autostart", 9) == 0)
                || (len == sizeof DEFAULT_NODE + 9
                    && strncmp(rule, DEFAULT_NODE ":autostart", len) == 0)) {
                off = value != NULL && strcasecmp(value + 2, "false") == 0;
            }
        } else if (ros && i + 1 < argc && strcmp(argv[i], "--params-file") == 0) {
            int why_not, given = readable(argv[i + 1], &why_not)
                ? file_autostart(argv[i + 1], rcl_get_default_allocator()) : -1;
            if (given >= 0) {
                file_off = given == 0;
            }
        }
    }
    if (off > 0 || (off < 0 && file_off)) {
        return 0;
    }
    snprintf(msg, size, "config file '%s': cannot read: %s", bad, strerror(why));
    return 1;
}

static void usage(FILE *to) {
    fprintf(to,
            "usage: " EXE " [-h] [--ros-args ...]\n\n"
            "pi_controller as a native rcl node (C): sprung_accel (Imu) -> valve_voltage\n"
            "(JointState effort, V). Node name pi_controller (-r __node:=NAME to rename);\n"
            "parameters from --params-file FILE and -p NAME:=VALUE as pi_controller's\n"
            "(docs/ECU.md, \"The native node\").\n");
}

static void fini(ecu_node *n) {
    if (n->have_set) {
        CHECKED(rcl_service_fini(&n->set_srv, &n->node));
    }
    if (n->have_get) {
        CHECKED(rcl_service_fini(&n->get_srv, &n->node));
    }
    if (n->have_accel) {
        CHECKED(rcl_subscription_fini(&n->accel_sub, &n->node));
    }
    if (n->have_act) {
        CHECKED(rcl_subscription_fini(&n->act_sub, &n->node));
    }
    if (n->have_pub) {
        CHECKED(rcl_publisher_fini(&n->pub, &n->node));
    }
    if (n->have_diag) {
        CHECKED(rcl_publisher_fini(&n->diag_pub, &n->node));
    }
    ecu_lifecycle_fini(&n->lc);
    CHECKED(rcl_node_fini(&n->node));
    CHECKED(rmw_serialized_message_fini(&n->buf));
    CHECKED(rcl_shutdown(&n->context));
    CHECKED(rcl_context_fini(&n->context));
    rcl_reset_error();
}

/* Whenever configured: open the inputs (lockstep: once their publishers are up), spin;
   a cleanup or error processing closes them and the loop waits for configure again. */
static void run(ecu_node *n, int *wake_fd) {
    int pinned = 0;
    while (!g_stop && !n->done) {
        if (ecu_valve_configured(&n->valve) && !n->have_accel) {
            if (open_inputs(n) != 0) {
                if (g_stop || n->done) {
                    break;
                }
                if (ecu_valve_configured(&n->valve)) {  /* a subscription refused */
                    n->exit_code = EXIT_ERROR;
                    break;
                }
                close_inputs(n);  /* cleaned up while waiting for the publishers */
                continue;
            }
            if (!pinned) {
                pin_controller(n->set.cpu_affinity);
                *wake_fd = hold_cpu_wake_latency(n->set.cpu_wake_latency);
                pinned = 1;
            }
        }
        spin(n);
        if (n->release) {
            close_inputs(n);
        }
    }
}

int main(int argc, char **argv) {
    static ecu_node nd;
    ecu_node *n = &nd;
    rcl_init_options_t io = rcl_get_zero_initialized_init_options();
    rcl_node_options_t no = rcl_node_get_default_options();
    rcl_publisher_options_t po = rcl_publisher_get_default_options();
    char note[512], msg[512];
    int i, wake_fd = -1, ros = 0;
    psr_ecu_params p;
    psr_ecu_error err;
    struct sigaction sa;
    int autostart_off = 0;

    for (i = 1; i < argc; i++) {  /* our own arguments: only --help */
        if (strcmp(argv[i], "--ros-args") == 0) {
            ros = 1;
        } else if (strcmp(argv[i], "--") == 0) {
            ros = 0;
        } else if (!ros && (strcmp(argv[i], "-h") == 0 || strcmp(argv[i], "--help") == 0)) {
            usage(stdout);
            return EXIT_OK;
        }
    }
    if (unreadable_params_file(argc, argv, msg, sizeof msg)) {
        error_line("%s", msg);
        return EXIT_ERROR;
    }
    configure_transport(note, sizeof note);
    n->alloc = rcl_get_default_allocator();
    n->context = rcl_get_zero_initialized_context();
    if (rcl_init_options_init(&io, n->alloc) != RCL_RET_OK
        || rcl_init(argc, (const char *const *)argv, &io, &n->context) != RCL_RET_OK) {
        error_line("invalid ROS arguments: %s", rcl_get_error_string().str);
        return EXIT_USAGE;
    }
    CHECKED(rcl_init_options_fini(&io));
    if (rcl_arguments_get_count_unparsed_ros(&n->context.global_arguments) > 0) {
        error_line("invalid ROS arguments: unknown ROS argument(s) after --ros-args");
        return EXIT_USAGE;
    }
    if (rcl_arguments_get_count_unparsed(&n->context.global_arguments) > 1) {
        int *idx = NULL;
        CHECKED(rcl_arguments_get_unparsed(&n->context.global_arguments, n->alloc, &idx));
        usage(stderr);
        error_line("unrecognized arguments: %s", idx != NULL ? argv[idx[1]] : "?");
        return EXIT_USAGE;
    }
    if (rcl_logging_configure(&n->context.global_arguments, &n->alloc) != RCL_RET_OK) {
        rcl_reset_error();  /* the console still works: the log file is the loss */
    }
    n->node = rcl_get_zero_initialized_node();
    if (rcl_node_init(&n->node, DEFAULT_NODE, "", &n->context, &no) != RCL_RET_OK) {
        error_line("cannot create the node: %s", rcl_get_error_string().str);
        return EXIT_USAGE;
    }
    snprintf(n->name, sizeof n->name, "%s", rcl_node_get_name(&n->node));
    g_log = rcl_node_get_logger_name(&n->node);
    /* values given at start are validated at start: with autostart, a refusal is the
       process's one line (exit 1); with autostart false, configure's to refuse (named) */
    if (load_settings(n, msg, sizeof msg, &autostart_off) != 0) {
        if (!autostart_off) {
            error_line("%s", msg);
            fini(n);
            return EXIT_ERROR;
        }
        refuse_start(n, msg);
    }
    derive_settings(n);
    law_params(n, &p);
    if (psr_ecu_init(&n->st, &p, &err) != PSR_ECU_OK) {
        snprintf(msg, sizeof msg, "%s: %s refused by psr_ecu", psr_ecu_status_param(err.status),
                 psr_ecu_status_range(err.status));
        if (n->set.autostart) {
            error_line("%s", msg);
            fini(n);
            return EXIT_ERROR;
        }
        refuse_start(n, msg);
        law_params(n, &p);
        if (psr_ecu_init(&n->st, &p, &err) != PSR_ECU_OK) {  /* the defaults: never */
            error_line("the default parameters refused by psr_ecu");
            fini(n);
            return EXIT_ERROR;
        }
    }
    n->dt_ns = (int64_t)llround(n->set.dt * 1e9);
    n->stale_ns = n->set.stale_ticks * n->dt_ns;
    n->n_steps = (int64_t)llround(n->set.duration / n->set.dt);
    n->failsafe_sent_ms = NAN;
    n->end.start_ns = mono_ns();
    n->end.duration_ns = (int64_t)llround(n->set.duration * 1e9);
    if (n->realtime) {
        n->end.start_timeout_ns = (int64_t)(n->set.start_timeout * 1e9);
        n->end.idle_timeout_ns = (int64_t)(n->set.idle_timeout * 1e9);
    }
    ecu_valve_encoder_init(&n->enc);
    n->buf = rmw_get_zero_initialized_serialized_message();
    if (rmw_serialized_message_init(&n->buf, 1024, &n->alloc) != RMW_RET_OK) {
        error_line("out of memory");
        fini(n);
        return EXIT_ERROR;
    }

    /* the valve_voltage publisher is configure's (lc_configure): none while unconfigured */
    n->diag_pub = rcl_get_zero_initialized_publisher();
    po.qos = samples_qos(10);  /* QOS_STATUS */
    if (rcl_publisher_init(&n->diag_pub, &n->node,
                           ROSIDL_GET_MSG_TYPE_SUPPORT(diagnostic_msgs, msg, DiagnosticArray),
                           "/diagnostics", &po) != RCL_RET_OK) {
        error_line("cannot create the /diagnostics publisher: %s", rcl_get_error_string().str);
        fini(n);
        return EXIT_ERROR;
    }
    n->have_diag = 1;
    if (open_services(n) != 0) {
        error_line("cannot create the parameter services: %s", rcl_get_error_string().str);
        fini(n);
        return EXIT_ERROR;
    }
    if (init_lifecycle(n) != 0) {
        error_line("cannot create the lifecycle services: %s", rcl_get_error_string().str);
        fini(n);
        return EXIT_ERROR;
    }
    n->diag_t0 = mono_ns();
    n->diag_next = n->diag_t0 + 1000000000LL;

    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);

    LOG_INFO("ecu_controller: native rcl node (C, psr_ecu in %s), node %s",
             sizeof(psr_real) == sizeof(double) ? "double" : "float",
             rcl_node_get_fully_qualified_name(&n->node));
    LOG_INFO("%s", note);
    if (!n->start_error[0]) {  /* refused: no scheduling applied (pi_controller's too) */
        if (!set_realtime_priority(n->set.sched_priority)) {
            set_fair_slice(n->set.sched_slice_us);
        }
        set_timer_slack(n->set.timer_slack_ns);
    }
    if (!n->set.autostart) {
        LOG_INFO("unconfigured: waiting for a lifecycle client (pneumatic-suspension lifecycle "
                 "%s configure)", n->name);
    } else if (autostart(n) != 0) {
        n->exit_code = EXIT_ERROR;
        n->done = 1;
    }
    run(n, &wake_fd);
    on_shutdown(n);
    if (wake_fd >= 0) {
        close(wake_fd);
    }
    fini(n);
    return n->exit_code;
}
