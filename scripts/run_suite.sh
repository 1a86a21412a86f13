#!/usr/bin/env bash
# Run the node suite (road_profile, plant, pi_controller, rms_metrics, + bag_recorder)
# for one paper case and configuration, then print the metrics table.
#
#   scripts/run_suite.sh [--case sine|random|step|1|2|3] [--config passive|pneumatic|integrated]
#                        [--mode lockstep|realtime] [--duration S] [--params FILE]
#                        [--out DIR] [--no-record | --record-all] [--sched-priority N]
#                        [--cpu-wake-latency auto|on|off] [--network]
#                        [--controller python|ecu]
#                        [--engage auto|manual|autostart]
#
# Defaults: case 2 (random), integrated, lockstep, the case's paper duration,
# config/case<N>_<case>_<config>[_realtime: realtime integrated].yaml, out dir runs/.
# Each run gets <out>/<date>-<time>_<case>_<config>_<mode>/ with params.yaml (the
# file the nodes ran), node logs, metrics.json, plant_stats.json, bag/ (when recording).
# The bag holds road_height, sprung_accel, valve_voltage, suspension_state (every
# plant quantity), actuator_state when the law reads it, suspension_metrics and
# /diagnostics; --record-all adds sprung_displacement, air_spring_pressure and
# actuator_state, which repeat suspension_state's values (the plant then publishes
# them every tick, which costs the loop: README "Benchmarks").
#
# Nodes start with `ros2 run pneumatic_suspension_ros <exe>` when ros2 is on PATH,
# else as the installed executables (install/pneumatic_suspension_ros/lib/...,
# found through AMENT_PREFIX_PATH or this repo's install/). ROS_DOMAIN_ID is
# picked unique when unset. The graph (which node gets which parameters, which
# writer waits for how many readers) and starting/stopping the nodes are
# `python -m pneumatic_suspension_ros.launch` (pneumatic_suspension_ros/launch/),
# the code the tests and benchmarks use too. Every node is stopped (SIGINT, then
# TERM, KILL) at the end or on Ctrl-C. --sched-priority N runs plant, pi_controller and road_profile
# at SCHED_FIFO N (root/CAP_SYS_NICE); realtime runs default to 20 where allowed,
# --sched-priority 0 runs them at normal priority. --cpu-wake-latency sets plant's and
# pi_controller's cpu_wake_latency (a 0 us PM QoS request on /dev/cpu_dma_latency held
# while they run, so idle CPUs poll instead of sleeping): auto (default) = on in realtime
# where the device is writable, on = in lockstep too, off = never (docs/NODES.md).
# --controller picks the controller that runs as pi_controller: python (default, the
# reference) or ecu (ecu_controller: the same node in C on rcl, the psr_ecu library;
# docs/ECU.md), in lockstep, realtime and --rig alike; <run>/controller.json says which
# ran. Without a C compiler at `make setup` there is no ecu_controller and --controller
# ecu refuses with setup's one-line reason.
# pi_controller, plant, road_profile and rig_adapter are managed (lifecycle) nodes:
# --engage auto (default) configures each through its lifecycle services as it starts
# and checks it is inactive, then activates the plant (or the rig adapter), the
# controller, then the road (the run's start), and at the end deactivates the
# controller (valve 0 V) first, then the rest; manual leaves the controller inactive
# (valve 0 V) for an operator to engage by hand (docs/HIL.md); autostart lets every node
# configure and activate itself (no lifecycle client).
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
# actuator_state (config/rig_default.yaml) also gets NS/ride_height and NS/delta_p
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
record_all=0
config_set=0 mode_set=0 prio=auto network=0 wake=auto controller=python engage=auto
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
        --record-all) record_all=1; shift ;;
        --sched-priority) prio="${2:?--sched-priority needs a value}"; shift 2 ;;
        --cpu-wake-latency) wake="${2:?--cpu-wake-latency needs a value}"; shift 2 ;;
        --engage) engage="${2:?--engage needs a value}"; shift 2 ;;
        --network) network=1; shift ;;   # discovery beyond this host (docs/HIL.md)
        --controller) controller="${2:?--controller needs a value}"; shift 2 ;;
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
py="python3"
if [ -n "${VIRTUAL_ENV:-}" ] && [ -x "$VIRTUAL_ENV/bin/python" ]; then py="$VIRTUAL_ENV/bin/python"; fi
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
    elif [ "$mode" = realtime ]; then
        why=$(PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}" "$py" -c '
from pneumatic_suspension_ros.nodes.scheduling import fifo_permission
print(fifo_permission(20) or "refused by the system, though permitted")' 2>/dev/null) || why="refused"
        echo "run_suite: realtime at normal priority: SCHED_FIFO 20 refused ($why); the loop may" \
             "stall beside busy processes (docs/INSTALL.md, 'Realtime priority')"
    fi
fi
if ! [[ "$prio" =~ ^[0-9]+$ ]] || [ "$prio" -gt 99 ]; then
    die "--sched-priority must be 0..99, not '$prio'"
fi
case "$wake" in auto|on|off) ;; *)
    die "--cpu-wake-latency must be auto, on or off, not '$wake'" ;; esac
case "$controller" in python|ecu) ;; *)
    die "--controller must be python or ecu, not '$controller'" ;; esac
case "$engage" in auto|manual|autostart) ;; *)
    die "--engage must be auto, manual or autostart, not '$engage'" ;; esac
if [ -n "$duration" ] && ! [[ "$duration" =~ ^[0-9]+([.][0-9]*)?$ ]]; then
    die "--duration must be a number of seconds, not '$duration'"
fi
for t in "$rig_start_timeout" "$rig_idle_timeout"; do
    if ! [[ "$t" =~ ^[0-9]+([.][0-9]*)?$ ]] || [[ "$t" =~ ^0*([.]0*)?$ ]]; then
        die "--rig-start-timeout/--rig-idle-timeout must be a positive number of seconds, not '$t'"
    fi
done
if [ "$record_all" = 1 ] && { [ "$record" = 0 ] || [ "$rig" = 1 ]; }; then
    die "--record-all is for a recorded simulated run (not with --no-record or --rig)"
fi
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

lib_dir=""
if ! command -v ros2 >/dev/null 2>&1; then
    IFS=: read -r -a prefixes <<< "${AMENT_PREFIX_PATH:-}"
    for prefix in "${prefixes[@]}" "$ROOT/install/$PKG"; do
        if [ -n "$prefix" ] && [ -x "$prefix/lib/$PKG/plant" ]; then lib_dir="$prefix/lib/$PKG"; break; fi
    done
    [ -n "$lib_dir" ] || die "no ros2 on PATH and no installed $PKG executables (run: make setup)"
fi
exe_dir_args=()   # the launcher starts nodes from lib_dir, else with `ros2 run`
if [ -n "$lib_dir" ]; then exe_dir_args=(--exe-dir "$lib_dir"); fi
if [ "$controller" = ecu ] && [ -n "$lib_dir" ] && [ ! -x "$lib_dir/ecu_controller" ]; then
    # no C compiler at setup: its one line, left beside the executables
    if [ -f "$lib_dir/ecu_controller.missing" ]; then die "--controller ecu: $(cat "$lib_dir/ecu_controller.missing")"; fi
    die "--controller ecu: no ecu_controller in $lib_dir (run: make setup)"
fi
controller_args=(--controller "$controller")
launch() {  # launch ARGS...: $PKG.launch's main (pneumatic_suspension_ros/launch/__main__.py),
    # this tree on sys.path of the launcher only: the nodes get the environment as it is
    "$py" -c 'import sys; sys.path.insert(0, sys.argv.pop(1))
from pneumatic_suspension_ros.launch.__main__ import main
sys.argv[0] = "python -m pneumatic_suspension_ros.launch"; sys.exit(main())' "$ROOT" "$@"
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
    # a file it rejects: one line naming the bad value (a YAML error's lines joined)
    local got
    got=$(PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}" "$py" -c '
import sys
from pneumatic_suspension_ros.model.config_io import load_suite_config
from pneumatic_suspension_ros.model.params import ParameterError
try:
    print(getattr(load_suite_config(sys.argv[1]).run, sys.argv[2]))
except ParameterError as exc:
    sys.exit(" ".join(str(exc).split()))' "$params" "$1" 2>&1) || die "$got"
    echo "$got"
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
        ${duration:+--duration "$duration"} "${sets[@]}" 2>"$run_dir/run_params.err") || {
        local err; err="$(tail -n 1 "$run_dir/run_params.err")"   # its one-line error
        rm -f "$run_dir/run_params.err"; rmdir "$run_dir" 2>/dev/null
        die "${err#run_params: error: }"; }
    rm -f "$run_dir/run_params.err"
    echo "${out#needs_actuator_state=}"
}
source_params="$params"
needs_actuator=$(write_params)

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
    if s["mode"] == "realtime":  # what a realtime run that strays from the model went through
        print(f"plant: longest stall {s['max_lag_ms']:.1f} ms (sample {s['max_lag_sample']}), "
              f"ticks that held the last voltage {s['late_answers']}")
if not doc["complete"]:
    sys.exit(1)
EOF
        echo "metrics JSON: $run_dir/metrics.json"
    else
        echo "run_suite: no metrics JSON (see $run_dir/rms_metrics.log)" >&2
        status=1
    fi
}

launcher=""
run_nodes() {  # run_nodes ARGS...: the launcher in the background (so a trap can run), status
    launch "$@" &
    launcher=$!
    local rc=0
    wait "$launcher" || rc=$?
    launcher=""
    if [ "$rc" = 130 ]; then   # it was interrupted (and has stopped every node)
        echo "run_suite: interrupted, stopping the nodes" >&2
        exit 130
    fi
    if [ "$rc" != 0 ]; then status=1; fi
}
cleanup_done=0
cleanup() {  # the launcher stops every node it started (SIGINT, TERM, KILL) when told to
    [ "$cleanup_done" = 1 ] && return
    cleanup_done=1
    if [ -n "$launcher" ]; then
        kill -INT "$launcher" 2>/dev/null || true
        wait "$launcher" 2>/dev/null || true
    fi
}
interrupted=0
trap 'interrupted=1; echo "run_suite: interrupted, stopping the nodes" >&2; cleanup; exit 130' INT TERM
trap cleanup EXIT

# ---- BEGIN --rig mode (HIL; docs/HIL.md): the suite without plant and road --------------
if [ "$rig" = 1 ]; then
    params="$run_dir/params.yaml"
    echo "run_suite: rig mode, no plant: sensors from $rig_ns, valve command to $rig_ns/valve_cmd"
    echo "run_suite: controller $controller"
    echo "run_suite: ROS_DOMAIN_ID=$ROS_DOMAIN_ID, run folder $run_dir, params $params"
    rig_args=(--run-dir "$run_dir" --needs-actuator "$needs_actuator" --record "$record"
              --rig-ns "$rig_ns" --start-timeout "$rig_start_timeout"
              --idle-timeout "$rig_idle_timeout" --prio "$prio" --wake "$wake"
              --engage "$engage" --run-seconds "${duration:-$(file_setting duration)}")
    if [ -n "$duration" ]; then rig_args+=(--duration "$duration"); fi
    if [ "$rig_adapter" = 0 ]; then rig_args+=(--no-adapter); fi
    if [ -n "$rig_adapter_params" ]; then rig_args+=(--adapter-params "$rig_adapter_params"); fi
    if [ "$rig_rebase" = 1 ]; then rig_args+=(--rebase); fi
    status=0
    # rms_metrics ends the run (final sample, or its own start/idle timeouts), bounded by
    # duration + both timeouts + 20 s even if it cannot; then the rest are stopped
    run_nodes rig "${rig_args[@]}" "${exe_dir_args[@]}" "${controller_args[@]}"
    print_summary
    if [ "$record" = 1 ]; then echo "bag: $run_dir/bag"; fi
    echo "logs: $run_dir/*.log"
    [ "$status" = 0 ] || exit 1
    exit 0
fi
# ---- END --rig mode ------------------------------------------------------------------------

label="case${case_no}_${case_name}_${config}"
graph_args=(--configuration "$config" --mode "$mode" --record "$record"
            --needs-actuator "$needs_actuator" --prio "$prio" --wake "$wake" --run-dir "$run_dir"
            --label "$label" --case-name "$case_name" --engage "$engage")
if [ "$record_all" = 1 ]; then graph_args+=(--record-all); fi
# the graph's node parameters (summary/stats paths, how many readers each lockstep
# writer waits for, sched priorities) go into the run's params.yaml
sets_text=$(launch sets "${graph_args[@]}") || die "cannot compute the node graph (see above)"
mapfile -t node_sets <<< "$sets_text"
write_params "${node_sets[@]}" > /dev/null
params="$run_dir/params.yaml"

echo "run_suite: case $case_no ($case_name), $config, $mode, controller $controller, params $source_params"
echo "run_suite: effective parameters (what the nodes get): $params"
echo "run_suite: ROS_DOMAIN_ID=$ROS_DOMAIN_ID, run folder $run_dir"

# rms_metrics, pi_controller, [bag_recorder], road_profile, plant; the run ends with the
# plant, rms_metrics exits by itself after the final sample; the rest get SIGINT, exit 0
status=0
run_nodes suite "${graph_args[@]}" "${exe_dir_args[@]}" "${controller_args[@]}"
print_summary
if [ "$record" = 1 ]; then
    if [ -d "$run_dir/bag" ]; then echo "bag: $run_dir/bag"; else echo "run_suite: no bag written" >&2; status=1; fi
fi
echo "logs: $run_dir/*.log"
[ "$status" = 0 ] || exit 1
exit 0
