#!/usr/bin/env bash
# Run a command of this repository as a real unprivileged user, in that user's own clone.
#
#   sudo scripts/as_user.sh [--user NAME] [--python PY] [--rtprio N] [--cap-sys-nice]
#                           [--busy] [--no-setup] [--] CMD...
#
# e.g. sudo scripts/as_user.sh --busy -- scripts/run_suite.sh --mode realtime --duration 60
#      sudo scripts/as_user.sh -- python -m benchmarks.suite --busy
#
# Why: an ordinary user has no CAP_SYS_NICE, an RLIMIT_RTPRIO of 0 and no
# write access to /dev/cpu_dma_latency, and the loop's figures differ with
# each (docs/INSTALL.md, "Realtime priority"). Emulating that as root
# (setpriv, prlimit) leaves root's files and its other capabilities; this runs
# the suite as the user it is measured for. Reproducible from any checkout:
#   1. as root: creates the user NAME (default psruser, useradd -m) when missing;
#   2. bundles this checkout's HEAD (committed work only: the commit is printed)
#      and, as the user, clones it into ~NAME/pneumatic_suspension_ros, or checks
#      that commit out there when the clone exists (its own changes discarded);
#   3. as the user: PYTHON=PY make setup (default /usr/bin/python3: an
#      interpreter under /root is not readable by other users), with this
#      shell's pip settings (PIP_*: the local indexes and wheels) passed on;
#   4. as the user, in the clone with scripts/env.sh sourced: CMD, under
#      RLIMIT_RTPRIO N (default 0, what limits.conf gives a user without a
#      grant; --rtprio 50 emulates the documented limits.conf line, where root holds
#      CAP_SYS_RESOURCE to raise the limit); --cap-sys-nice: the user's command holds
#      CAP_SYS_NICE as an ambient capability (setpriv), as systemd's
#      AmbientCapabilities=CAP_SYS_NICE grants it; --busy: beside
#      one busy process of the same user (python3 -c 'while 1: pass'), killed when
#      CMD ends (the "one busy process" load of docs/INSTALL.md's figures).
# Nothing of this checkout is written. Exit status: CMD's.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
USER_NAME=psruser
PY=/usr/bin/python3
RTPRIO=0
SETUP=1
BUSY=0
CAPS=0
RUN_WITH_CAP=0  # the command only (below), not the setup
LIMIT=""  # RLIMIT_RTPRIO around the command only (below)

usage() { sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; }
die() { echo "as_user: error: $*" >&2; exit 2; }

while [ $# -gt 0 ]; do
    case "$1" in
        --user) USER_NAME="${2:?--user needs a name}"; shift 2 ;;
        --python) PY="${2:?--python needs an interpreter}"; shift 2 ;;
        --rtprio) RTPRIO="${2:?--rtprio needs a number}"; shift 2 ;;
        --no-setup) SETUP=0; shift ;;
        --busy) BUSY=1; shift ;;
        --cap-sys-nice) CAPS=1; shift ;;
        -h|--help) usage; exit 0 ;;
        --) shift; break ;;
        -*) die "unknown option $1 (--help)" ;;
        *) break ;;
    esac
done
[ $# -gt 0 ] || die "no command given (--help)"
[[ "$RTPRIO" =~ ^[0-9]+$ ]] && [ "$RTPRIO" -le 99 ] || die "--rtprio $RTPRIO: expected 0-99"
[ "$(id -u)" -eq 0 ] || die "run as root (it creates the user and runs as it; an ordinary user runs the command directly)"
[ "$USER_NAME" != root ] || die "--user root: the point is an unprivileged user"

if ! id -u "$USER_NAME" >/dev/null 2>&1; then
    useradd -m -s /bin/bash "$USER_NAME"
    echo "as_user: created user $USER_NAME"
fi
HOME_DIR="$(getent passwd "$USER_NAME" | cut -d: -f6)"
[ -d "$HOME_DIR" ] || die "$USER_NAME has no home directory $HOME_DIR"
DEST="$HOME_DIR/pneumatic_suspension_ros"

as_user() {
    # a clean environment: the user's own HOME and PATH, this shell's pip settings
    local pass=()
    while IFS='=' read -r name _; do
        pass+=("$name=${!name}")
    done < <(env | grep -E '^PIP_[A-Z_]*=' || true)
    local runas=(runuser -u "$USER_NAME" --)
    if [ "$RUN_WITH_CAP" -eq 1 ]; then
        runas=(setpriv --reuid="$USER_NAME" --regid="$(id -g "$USER_NAME")" --init-groups
               --inh-caps=+sys_nice --ambient-caps=+sys_nice --)
    fi
    ${LIMIT:+prlimit --rtprio="$LIMIT:$LIMIT" --} "${runas[@]}" env -i HOME="$HOME_DIR" USER="$USER_NAME" LOGNAME="$USER_NAME" \
        PATH=/usr/local/bin:/usr/bin:/bin LANG=C.UTF-8 TERM="${TERM:-dumb}" \
        ${ROS_DOMAIN_ID:+ROS_DOMAIN_ID="$ROS_DOMAIN_ID"} "${pass[@]}" "$@"
}

COMMIT="$(git -C "$ROOT" rev-parse HEAD)"
BUNDLE="$(mktemp /tmp/as_user.XXXXXX.bundle)"
trap 'rm -f "$BUNDLE"' EXIT
git -C "$ROOT" bundle create --quiet "$BUNDLE" HEAD 2>/dev/null \
    || git -C "$ROOT" bundle create "$BUNDLE" HEAD >/dev/null 2>&1
chmod 644 "$BUNDLE"
if [ -d "$DEST/.git" ]; then
    as_user git -C "$DEST" fetch --quiet "$BUNDLE" HEAD
    as_user git -C "$DEST" -c advice.detachedHead=false checkout --quiet --force --detach FETCH_HEAD
else
    as_user git -c advice.detachedHead=false clone --quiet "$BUNDLE" "$DEST"
    as_user git -C "$DEST" -c advice.detachedHead=false checkout --quiet --detach "$COMMIT"
fi
[ "$(as_user git -C "$DEST" rev-parse HEAD)" = "$COMMIT" ] || die "$DEST is not at $COMMIT"
echo "as_user: $USER_NAME (uid $(id -u "$USER_NAME")) in $DEST at ${COMMIT:0:12}" \
     "$(git -C "$ROOT" diff --quiet HEAD 2>/dev/null || echo '(this checkout has uncommitted changes: not included)')"

if [ "$SETUP" -eq 1 ]; then
    as_user bash -c 'cd "$1" && PYTHON="$2" make setup' _ "$DEST" "$PY"
fi

# the limit set by root around runuser (the user could only lower it), as PAM's
# limits.conf would have set it at login; above the hard limit it needs CAP_SYS_RESOURCE
# (a container may not grant it)
prlimit --rtprio="$RTPRIO:$RTPRIO" -- true 2>/dev/null \
    || die "--rtprio $RTPRIO: cannot raise RLIMIT_RTPRIO above the hard limit $(ulimit -Hr) here (no CAP_SYS_RESOURCE); grant it in limits.conf instead (docs/INSTALL.md)"
LIMIT="$RTPRIO"
RUN_WITH_CAP="$CAPS"
echo "as_user: as $USER_NAME: $(as_user bash -c 'echo "RLIMIT_RTPRIO $(ulimit -r)," \
    "$(grep CapEff /proc/self/status | tr -s "\t " " "),"; \
    test -w /dev/cpu_dma_latency && echo "cpu_dma_latency writable" \
    || echo "cpu_dma_latency not writable"' | tr '\n' ' ')- $(uptime | sed 's/.*load/load/')"
rc=0
# shellcheck disable=SC2016  # expanded by the user's shell
as_user bash -c 'cd "$1" && busy="$2" && shift 2 && source scripts/env.sh
    if [ "$busy" = 1 ]; then
        python3 -c "while 1: pass" & pid=$!
        trap "kill $pid 2>/dev/null" EXIT
        echo "as_user: one busy process beside the command (pid $pid)"
    fi
    status=0; "$@" || status=$?; exit "$status"' _ "$DEST" "$BUSY" "$@" || rc=$?
echo "as_user: done (exit $rc) - $(uptime | sed 's/.*load/load/')"
exit "$rc"
