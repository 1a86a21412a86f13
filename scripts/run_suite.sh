#!/usr/bin/env bash
# Run the node suite (road_profile, plant, pi_controller, rms_metrics, + bag_recorder)
# for one paper case and configuration, then print the metrics table.
#
#   scripts/run_suite.sh [--case sine|random|step|1|2|3] [--config passive|pneumatic|integrated]
#                        [--mode lockstep|realtime] [--duration S] [--params FILE]
#                        [--out DIR] [--no-record] [--sched-priority N] [--network]
#
# Defaults: case 2 (random), integrated, lockstep, the case's paper duration,
# config/case<N>_<case>_<config>[_realtime: realtime integrated].yaml, out dir runs/.
# Each run gets <out>/<date>-<time>_<case>_<config>_<mode>/ with params.yaml (the
# file the nodes ran), node logs, metrics.json, plant_stats.json, bag/ (when recording).
#
# Nodes start with `ros2 run pneumatic_suspension_ros <exe>` when ros2 is on PATH,
# else as the installed executables (install/pneumatic_suspension_ros/lib/...,
# found through AMENT_PREFIX_PATH or this repo's install/). ROS_DOMAIN_ID is
# picked unique when unset. Every node is stopped (SIGINT, then TERM, KILL) at
# the end or on Ctrl-C. --sched-priority N runs plant, pi_controller and road_profile
# at SCHED_FIFO N (root/CAP_SYS_NICE); realtime runs default to 20 where allowed,
# --sched-priority 0 runs them at normal priority.
# Exit status: 0 when every node exited cleanly, else 1.
#
# --- rig mode (docs/HIL.md) -------------------------------------------------------
#   scripts/run_suite.sh --rig [--rig-ns NS] [--rig-adapter FILE | --no-adapter]
#                        [--rig-rebase] [--duration S] [--params FILE] [--out DIR] [--no-record]
#                        [--rig-start-timeout S] [--rig-idle-timeout S]
# No plant and no road: the rig is the plant. rig_adapter converts the rig's
# NS/imu, NS/pressure, NS/displacement (default NS /rig; maps from the adapter
# params FILE) to the suite's topics, pi_controller drives NS/valve_cmd,
# rms_metrics (source sprung_topics) and bag_recorder run as usual. With
# --no-adapter the rig publishes NS/sprung_accel and NS/sprung_displacement
# itself and controller and metrics are remapped to them. A law that reads
# actuator_state (config/rig_skyhook.yaml) also gets NS/ride_height and NS/delta_p
# through the adapter (actuator_enabled), or NS/actuator_state without it. Realtime,
# config/rig_default.yaml unless --params; ends after --duration (the final
# sample) or on Ctrl-C, and whatever the rig does: controller, metrics and
# adapter end by themselves when no rig sample came within --rig-start-timeout
# (default 60 s) of their start, none for --rig-idle-timeout (default 5 s), or
# that long after the duration has passed; the script stops them all after
# start + duration + both timeouts + 20 s at the latest (exit 1 if incomplete).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PKG=pneumatic_suspension_ros

usage() { awk 'NR > 1 && /^set -euo pipefail/ { exit } NR > 1 { sub(/^# ?/, ""); print }' \
              "${BASH_SOURCE[0]}"; }   # the header comment, whatever its length
die() { echo "run_suite: error: $*" >&2; exit 2; }

case_arg=random config=integrated mode=lockstep duration="" params="" out="$ROOT/runs" record=1
config_set=0 mode_set=0 prio=auto network=0
rig=0 rig_ns=/rig rig_adapter_params="" rig_adapter=1 rig_rebase=0   # --rig mode (docs/HIL.md)
rig_start_timeout=60 rig_idle_timeout=5
while [ $# -gt 0 ]; do
    case "$1" in
        --rig) rig=1; shift ;;
        --rig-ns) rig_ns="${2:?--rig-ns needs a value}"; shift 2 ;;
        --rig-adapter) rig_adapter_params="${2:?--rig-adapter needs a file}"; shift 2 ;;
        --no-adapter) rig_adapter=0; shift ;;
        --rig-rebase) rig_rebase=1; shift ;;
        --rig-start-timeout) rig_start_timeout="${2:?--rig-start-timeout needs a value}"; shift 2 ;;
        --rig-idle-timeout) rig_idle_timeout="${2:?--rig-idle-timeout needs a value}"; shift 2 ;;
        --case) case_arg="${2:?--case needs a value}"; shift 2 ;;
        --config) config="${2:?--config needs a value}"; config_set=1; shift 2 ;;
        --mode) mode="${2:?--mode needs a value}"; mode_set=1; shift 2 ;;
        --duration) duration="${2:?--duration needs a value}"; shift 2 ;;
        --params) params="${2:?--params needs a value}"; shift 2 ;;
        --out) out="${2:?--out needs a value}"; shift 2 ;;
        --no-record) record=0; shift ;;
        --sched-priority) prio="${2:?--sched-priority needs a value}"; shift 2 ;;
        --network) network=1; shift ;;   # discovery beyond this host (docs/HIL.md)
        -h|--help) usage; exit 0 ;;
        *) usage >&2; die "unknown argument: $1" ;;
    esac
done

case "$case_arg" in
    1|sine) case_no=1 case_name=sine ;;
    2|random) case_no=2 case_name=random ;;
    3|step) case_no=3 case_name=step ;;
    *) die "--case must be sine, random, step (or 1, 2, 3), not '$case_arg'" ;;
esac
case "$config" in passive|pneumatic|integrated) ;; *)
    die "--config must be passive, pneumatic or integrated, not '$config'" ;; esac
case "$mode" in lockstep|realtime) ;; *) die "--mode must be lockstep or realtime, not '$mode'" ;; esac
if [ "$prio" = auto ]; then
    # realtime runs match the model only when the loop gets the CPU when it needs it
    # (bench_realtime_model: within 2.6 % at SCHED_FIFO 20, off by 50-1400 % without
    # on a busy 2-core machine); where the scheduler refuses, run at normal priority
    prio=0
    if [ "$mode" = realtime ] && { chrt -f 20 true 2>/dev/null \
            || python3 -c 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))' \
               2>/dev/null; }; then
        prio=20
        echo "run_suite: realtime: plant, pi_controller and road_profile at SCHED_FIFO 20" \
             "(--sched-priority 0: normal priority)"
    fi
fi
if ! [[ "$prio" =~ ^[0-9]+$ ]] || [ "$prio" -gt 99 ]; then
    die "--sched-priority must be 0..99, not '$prio'"
fi
if [ -n "$duration" ] && ! [[ "$duration" =~ ^[0-9]+([.][0-9]*)?$ ]]; then
    die "--duration must be a number of seconds, not '$duration'"
fi
for t in "$rig_start_timeout" "$rig_idle_timeout"; do
    if ! [[ "$t" =~ ^[0-9]+([.][0-9]*)?$ ]] || [[ "$t" =~ ^0*([.]0*)?$ ]]; then
        die "--rig-start-timeout/--rig-idle-timeout must be a positive number of seconds, not '$t'"
    fi
done
if [ "$rig" = 1 ]; then   # --rig mode (docs/HIL.md): a rig runs in real time, with its actuator
    if [ "$mode" = lockstep ] && [ "$mode_set" = 1 ]; then die "--rig runs in realtime mode only"; fi
    mode=realtime config=integrated case_name=rig mode_set=1 config_set=1
    [ -n "$params" ] || params="$ROOT/config/rig_default.yaml"
    [[ "$rig_ns" =~ ^/?[A-Za-z_][A-Za-z0-9_/]*$ ]] || die "--rig-ns: '$rig_ns' is not a namespace"
    rig_ns="/${rig_ns#/}"; rig_ns="${rig_ns%/}"
    if [ -n "$rig_adapter_params" ]; then
        [ -r "$rig_adapter_params" ] || die "cannot read --rig-adapter file '$rig_adapter_params'"
        rig_adapter_params="$(cd "$(dirname "$rig_adapter_params")" && pwd)/$(basename "$rig_adapter_params")"
    fi
fi

# ------------------------------------------------------------------ environment
if [ -z "${AMENT_PREFIX_PATH:-}" ] && [ -f "$ROOT/scripts/env.sh" ]; then
    # shellcheck source=/dev/null
    . "$ROOT/scripts/env.sh"
elif [ -z "${AMENT_PREFIX_PATH:-}" ] && [ -f "$ROOT/install/setup.bash" ]; then
    set +u
    # shellcheck source=/dev/null
    . "$ROOT/install/setup.bash"
    set -u
fi
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Discovery stays on this host unless --network (a controller or rig on another
# host: docs/HIL.md): a stray node elsewhere on the subnet must not join the loop
# (a second publisher on valve_voltage). --network keeps the caller's settings
# (ROS default SUBNET; or LOCALHOST + ROS_STATIC_PEERS for unicast).
if [ "$network" = 0 ]; then
    export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    unset ROS_STATIC_PEERS
fi
if [ -z "${ROS_DOMAIN_ID:-}" ]; then
    export ROS_DOMAIN_ID=$(( 102 + $$ % 130 ))   # clear of the tests' 1..101
fi
export PYTHONUNBUFFERED=1
py="python3"
if [ -n "${VIRTUAL_ENV:-}" ] && [ -x "$VIRTUAL_ENV/bin/python" ]; then py="$VIRTUAL_ENV/bin/python"; fi

lib_dir=""
if ! command -v ros2 >/dev/null 2>&1; then
    IFS=: read -r -a prefixes <<< "${AMENT_PREFIX_PATH:-}"
    for prefix in "${prefixes[@]}" "$ROOT/install/$PKG"; do
        if [ -n "$prefix" ] && [ -x "$prefix/lib/$PKG/plant" ]; then lib_dir="$prefix/lib/$PKG"; break; fi
    done
    [ -n "$lib_dir" ] || die "no ros2 on PATH and no installed $PKG executables (run: make setup)"
fi
node_cmd() {  # node_cmd EXE -> the command words that start it
    if [ -z "$lib_dir" ]; then echo "ros2 run $PKG $1"; else echo "$lib_dir/$1"; fi
}

params_given=1
if [ -z "$params" ]; then
    params_given=0
    name="case${case_no}_${case_name}_${config}.yaml"
    # realtime integrated: the d = 1 rig law (the paper PI diverges with one tick of delay)
    if [ "$mode" = realtime ] && [ "$config" = integrated ]; then
        name="case${case_no}_${case_name}_integrated_realtime.yaml"
    fi
    for dir in "$ROOT/config" "${lib_dir%/lib/$PKG}/share/$PKG/config"; do
        if [ -f "$dir/$name" ]; then params="$dir/$name"; break; fi
    done
    [ -n "$params" ] || die "no config file $name (config/ or the install's share/$PKG/config)"
fi
[ -r "$params" ] || die "cannot read params file '$params'"
params="$(cd "$(dirname "$params")" && pwd)/$(basename "$params")"

file_setting() {  # file_setting KEY -> the '/**' run setting of the params file
    PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}" "$py" -c '
import sys
from pneumatic_suspension_ros.model.config_io import load_suite_config
print(getattr(load_suite_config(sys.argv[1]).run, sys.argv[2]))' "$params" "$1" \
        || die "params file '$params' is invalid (see above)"
}
# With --params FILE the file decides what --config/--mode do not say.
if [ "$params_given" = 1 ]; then
    if [ "$config_set" = 0 ]; then config="$(file_setting configuration)"; fi
    if [ "$mode_set" = 0 ]; then mode="$(file_setting mode)"; fi
fi

run_dir="$out/$(date +%Y%m%d-%H%M%S)_${case_name}_${config}_${mode}"
mkdir -p "$run_dir"
run_dir="$(cd "$run_dir" && pwd)"

# <run>/params.yaml: the params file with every override below merged in, validated; the
# nodes get only this file, so `pneumatic-suspension simulate --params <run>/params.yaml`
# is the run's offline prediction. write_params SET... (node.key=value) -> needs_actuator_state
write_params() {
    local sets=() kv out
    for kv in "$@"; do sets+=(--set "$kv"); done
    out=$(PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}" "$py" -m "$PKG.run_params" \
        --params "$params" --out "$run_dir/params.yaml" --mode "$mode" --configuration "$config" \
        ${duration:+--duration "$duration"} "${sets[@]}") || die "cannot write $run_dir/params.yaml (see above)"
    echo "${out#needs_actuator_state=}"
}
source_params="$params"
needs_actuator=$(write_params)

# Rig mode: every node gets the params file and node-scoped overrides
# (-p node:name:=value): rcl lets a file's node section beat a plain -p.
overrides() {  # overrides NODE -> -p words
    local node=$1
    echo "-p $node:mode:=$mode -p $node:configuration:=$config"
    if [ -n "$duration" ]; then echo "-p $node:duration:=$duration"; fi
    case "$node" in plant|pi_controller|road_profile)
        if [ "$prio" != 0 ]; then echo "-p $node:sched_priority:=$prio"; fi ;;
    esac
}

declare -a pids=() names=()
start() {  # start NAME EXE ARGS... : own session (process group), log in the run dir
    local name=$1 exe=$2; shift 2
    # shellcheck disable=SC2046
    setsid $(node_cmd "$exe") "$@" > "$run_dir/$name.log" 2>&1 < /dev/null &
    pids+=("$!"); names+=("$name")
}
alive() { kill -0 "$1" 2>/dev/null; }

stop_others() {  # stop_others PID...: SIGINT every other node and wait; non-zero exits set status=1
    local i pid rc skip
    for i in "${!pids[@]}"; do
        pid=${pids[$i]}
        for skip in "$@"; do [ "$pid" = "$skip" ] && continue 2; done
        kill -INT -- "-$pid" 2>/dev/null || true
    done
    for i in "${!pids[@]}"; do
        pid=${pids[$i]}
        for skip in "$@"; do [ "$pid" = "$skip" ] && continue 2; done
        rc=0
        for _ in $(seq 150); do alive "$pid" || break; sleep 0.1; done
        wait "$pid" || rc=$?
        if [ "$rc" != 0 ]; then echo "run_suite: ${names[$i]} exited with $rc" >&2; status=1; fi
    done
}

print_summary() {  # the metrics table, + the plant's timing when a plant ran; status=1 if incomplete
    if [ -f "$run_dir/metrics.json" ]; then
        PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}" "$py" - "$run_dir" <<'EOF' || status=1
import json, sys
from pathlib import Path
from pneumatic_suspension_ros.model.metrics import format_table
run = Path(sys.argv[1])
doc = json.loads((run / "metrics.json").read_text())
print(format_table({doc["label"]: doc["metrics"]}))
print(f"samples {doc['samples']}/{doc['samples_expected']}, missing {doc['missing']}, "
      f"complete {doc['complete']}")
stats = run / "plant_stats.json"
if stats.exists():
    s = json.loads(stats.read_text())
    print(f"plant: {s['mode']}, wall {s['wall_time_s']:.3f} s, real-time factor "
          f"{s['real_time_factor']:.3f}, {s['tick_rate_hz']:.1f} ticks/s, overruns {s['overruns']}, "
          f"drift {s['drift_ms']:.3f} ms, sample->valve latency p50/p99/p99.9 "
          f"{s['latency_p50_ms']:.3f}/{s['latency_p99_ms']:.3f}/{s['latency_p999_ms']:.3f} ms")
if not doc["complete"]:
    sys.exit(1)
EOF
        echo "metrics JSON: $run_dir/metrics.json"
    else
        echo "run_suite: no metrics JSON (see $run_dir/rms_metrics.log)" >&2
        status=1
    fi
}

stop_all() {  # SIGINT every group, then TERM, then KILL; wait for all
    local sig pid i deadline
    for sig in INT TERM KILL; do
        local any=0
        for pid in "${pids[@]}"; do
            if kill -0 -- "-$pid" 2>/dev/null; then kill "-$sig" -- "-$pid" 2>/dev/null || true; any=1; fi
        done
        [ "$any" = 1 ] || break
        deadline=$((SECONDS + 10))
        while [ $SECONDS -lt $deadline ]; do
            any=0
            for pid in "${pids[@]}"; do kill -0 -- "-$pid" 2>/dev/null && any=1; done
            [ "$any" = 1 ] || break
            sleep 0.1
        done
    done
    for i in "${!pids[@]}"; do wait "${pids[$i]}" 2>/dev/null || true; done
}
cleanup_done=0
cleanup() {
    [ "$cleanup_done" = 1 ] && return
    cleanup_done=1
    stop_all
}
interrupted=0
trap 'interrupted=1; echo "run_suite: interrupted, stopping the nodes" >&2; cleanup; exit 130' INT TERM
trap cleanup EXIT

# ---- BEGIN --rig mode (HIL; docs/HIL.md): the suite without plant and road --------------
if [ "$rig" = 1 ]; then
    params="$run_dir/params.yaml"
    echo "run_suite: rig mode, no plant: sensors from $rig_ns, valve command to $rig_ns/valve_cmd"
    echo "run_suite: ROS_DOMAIN_ID=$ROS_DOMAIN_ID, run folder $run_dir, params $params"
    ctrl_remaps=(-r "valve_voltage:=$rig_ns/valve_cmd")
    ends() {  # ends NODE -> the end conditions that do not depend on the rig
        echo "-p $1:start_timeout:=$rig_start_timeout -p $1:idle_timeout:=$rig_idle_timeout"
    }
    metrics_remaps=()
    sensed=(sprung_accel sprung_displacement air_spring_pressure)
    if [ "$rig_adapter" = 1 ]; then
        adapter_args=(--ros-args --params-file "$params")
        if [ -n "$rig_adapter_params" ]; then adapter_args+=(--params-file "$rig_adapter_params"); fi
        # rms_metrics pairs accel with displacement (source sprung_topics)
        adapter_args+=(-p rig_adapter:displacement_enabled:=true)
        if [ "$rig_rebase" = 1 ]; then adapter_args+=(-p rig_adapter:rebase_stamps:=true); fi
        # shellcheck disable=SC2207
        adapter_args+=($(ends rig_adapter) -p rig_adapter:mode:=realtime)
        if [ -n "$duration" ]; then adapter_args+=(-p "rig_adapter:duration:=$duration"); fi
        adapter_args+=(-r "rig/imu:=$rig_ns/imu" -r "rig/pressure:=$rig_ns/pressure"
                       -r "rig/displacement:=$rig_ns/displacement")
        rig_topics=("$rig_ns/imu" "$rig_ns/pressure" "$rig_ns/displacement")
        if [ "$needs_actuator" = 1 ]; then
            # the law reads actuator_state: the rig's ride-height sensor and dP transducer
            adapter_args+=(-p rig_adapter:actuator_enabled:=true
                           -r "rig/ride_height:=$rig_ns/ride_height" -r "rig/delta_p:=$rig_ns/delta_p")
            rig_topics+=("$rig_ns/ride_height" "$rig_ns/delta_p")
            sensed+=(actuator_state)
        fi
        start rig_adapter rig_adapter "${adapter_args[@]}"
    else
        ctrl_remaps+=(-r "sprung_accel:=$rig_ns/sprung_accel")
        if [ "$needs_actuator" = 1 ]; then
            ctrl_remaps+=(-r "actuator_state:=$rig_ns/actuator_state")
        fi
        metrics_remaps=(-r "sprung_accel:=$rig_ns/sprung_accel"
                        -r "sprung_displacement:=$rig_ns/sprung_displacement")
        sensed=("$rig_ns/sprung_accel" "$rig_ns/sprung_displacement" "$rig_ns/air_spring_pressure")
        rig_topics=()
    fi
    # shellcheck disable=SC2046
    start rms_metrics rms_metrics --ros-args --params-file "$params" $(overrides rms_metrics) \
        $(ends rms_metrics) -p rms_metrics:source:=sprung_topics -p "rms_metrics:summary_path:=$run_dir/metrics.json" \
        -p rms_metrics:label:=rig "${metrics_remaps[@]}"
    metrics_pid=${pids[${#pids[@]}-1]}
    # shellcheck disable=SC2046
    start pi_controller pi_controller --ros-args --params-file "$params" \
        $(overrides pi_controller) $(ends pi_controller) "${ctrl_remaps[@]}"
    if [ "$record" = 1 ]; then
        topics=""
        for t in "${rig_topics[@]}" "${sensed[@]}" "$rig_ns/valve_cmd" suspension_metrics /diagnostics; do
            topics="$topics${topics:+,}'$t'"
        done
        start bag_recorder bag_recorder --ros-args -p "output:=$run_dir/bag" -p "topics:=[$topics]" \
            -p "custom_data:=['label=rig','configuration=integrated','mode=realtime']"
    fi
    status=0
    # rms_metrics exits after the final sample, or by its own end conditions; the bound
    # here holds even if it cannot (a node wedged in the middleware)
    run_s="${duration:-$(file_setting duration)}"
    limit=$("$py" -c 'import sys; print(int(sum(map(float, sys.argv[1:]))) + 20)' \
        "$run_s" "$rig_start_timeout" "$rig_idle_timeout")
    deadline=$((SECONDS + limit))
    while alive "$metrics_pid" && [ $SECONDS -lt $deadline ]; do sleep 0.2; done
    if alive "$metrics_pid"; then
        echo "run_suite: rms_metrics still running after $limit s: stopping the rig run" >&2
        kill -INT -- "-$metrics_pid" 2>/dev/null || true
        for _ in $(seq 100); do alive "$metrics_pid" || break; sleep 0.1; done
        status=1
    fi
    rc=0
    wait "$metrics_pid" || rc=$?
    if [ "$rc" != 0 ]; then echo "run_suite: rms_metrics exited with $rc" >&2; status=1; fi
    stop_others "$metrics_pid"
    cleanup
    print_summary
    if [ "$record" = 1 ]; then echo "bag: $run_dir/bag"; fi
    echo "logs: $run_dir/*.log"
    [ "$status" = 0 ] || exit 1
    exit 0
fi
# ---- END --rig mode ------------------------------------------------------------------------

subscribers=1
if [ "$record" = 1 ]; then subscribers=2; fi   # + the recorder
accel_subscribers=0
if [ "$config" = integrated ]; then accel_subscribers=1; fi
if [ "$record" = 1 ]; then accel_subscribers=$((accel_subscribers + 1)); fi
# lockstep writers hold their first sample until every reader is matched (docs/NODES.md)
sensor_subscribers=$record
valve_subscribers=$record
if [ "$config" = integrated ]; then valve_subscribers=$((record + 1)); fi
# actuator_state: the controller when its law reads it, + the recorder (integrated runs)
actuator_subscribers=$needs_actuator
if [ "$config" = integrated ]; then actuator_subscribers=$((needs_actuator + record)); fi
recorded="'road_height','sprung_accel','sprung_displacement','air_spring_pressure','suspension_state','valve_voltage'"
if [ "$config" = integrated ]; then recorded="$recorded,'actuator_state'"; fi
node_sets=("rms_metrics.summary_path=$run_dir/metrics.json"
           "rms_metrics.label=case${case_no}_${case_name}_${config}"
           "pi_controller.wait_valve_subscribers=$valve_subscribers"
           "road_profile.wait_subscribers=$subscribers"
           "plant.stats_path=$run_dir/plant_stats.json"
           "plant.wait_state_subscribers=$subscribers"
           "plant.wait_accel_subscribers=$accel_subscribers"
           "plant.wait_sensor_subscribers=$sensor_subscribers"
           "plant.wait_actuator_subscribers=$actuator_subscribers")
if [ "$prio" != 0 ]; then
    node_sets+=("plant.sched_priority=$prio" "pi_controller.sched_priority=$prio"
                "road_profile.sched_priority=$prio")
fi
write_params "${node_sets[@]}" > /dev/null
params="$run_dir/params.yaml"

echo "run_suite: case $case_no ($case_name), $config, $mode, params $source_params"
echo "run_suite: effective parameters (what the nodes get): $params"
echo "run_suite: ROS_DOMAIN_ID=$ROS_DOMAIN_ID, run folder $run_dir"

start rms_metrics rms_metrics --ros-args --params-file "$params"
start pi_controller pi_controller --ros-args --params-file "$params"
if [ "$record" = 1 ]; then
    start bag_recorder bag_recorder --ros-args -p "output:=$run_dir/bag" \
        -p "topics:=[$recorded,'suspension_metrics','/diagnostics']" \
        -p "custom_data:=['label=case${case_no}_${case_name}_${config}','case=${case_name}','configuration=${config}','mode=${mode}']"
fi
start road_profile road_profile --ros-args --params-file "$params"
start plant plant --ros-args --params-file "$params"

status=0
plant_pid=${pids[${#pids[@]}-1]}
metrics_pid=${pids[0]}
wait "$plant_pid" || status=$?
if [ "$status" != 0 ]; then echo "run_suite: plant exited with $status" >&2; fi
# rms_metrics exits by itself after the final sample; give it a moment
for _ in $(seq 100); do alive "$metrics_pid" || break; sleep 0.1; done
metrics_rc=0
if alive "$metrics_pid"; then
    kill -INT -- "-$metrics_pid" 2>/dev/null || true
fi
wait "$metrics_pid" || metrics_rc=$?
if [ "$metrics_rc" != 0 ]; then echo "run_suite: rms_metrics exited with $metrics_rc" >&2; status=1; fi

# the rest run until stopped: SIGINT, and they must exit 0
stop_others "$plant_pid" "$metrics_pid"
cleanup
print_summary
if [ "$record" = 1 ]; then
    if [ -d "$run_dir/bag" ]; then echo "bag: $run_dir/bag"; else echo "run_suite: no bag written" >&2; status=1; fi
fi
echo "logs: $run_dir/*.log"
[ "$status" = 0 ] || exit 1
exit 0
