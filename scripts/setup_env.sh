#!/usr/bin/env bash
# Set up everything this repo needs, from PyPI only (no ROS distro required):
#   1. .venv/           Python venv with requirements.txt (rclpy + Fast DDS wheels,
#                       numpy/scipy/..., colcon, pytest, ruff)
#   2. build/ install/  `colcon build` of this package in the standard ament
#                       layout: install/pneumatic_suspension_ros/lib/
#                       pneumatic_suspension_ros/<executable>, ament index marker,
#                       share/pneumatic_suspension_ros/{package.xml,config/}; setup.py
#                       also compiles the native controller ecu_controller (ecu/, C on
#                       the wheels' rcl; docs/ECU.md): without a C compiler one line
#                       says so and the Python suite stays usable, a C build that
#                       fails fails the setup
# Afterwards: `source scripts/env.sh` (or `source install/setup.bash` with
# .venv/bin on PATH) and run the executables. The offline CLI alone
# (.venv/bin/pneumatic-suspension) also runs after just `source .venv/bin/activate`.
#
# Idempotent and fast when nothing changed: pip runs only when requirements.txt
# or the interpreter changed, colcon only when a packaged file changed.
#
# Environment knobs:
#   PYTHON=python3.12      interpreter for .venv (default: python3, >= 3.11); an
#                          existing .venv of another Python version is recreated
#   PSR_FORCE_BUILD=1      rebuild with colcon even if nothing changed
#   PSR_SYMLINK_INSTALL=1  `colcon build --symlink-install` (edits to .py files
#                          apply without rebuilding; see docs/INSTALL.md)
#   PSR_VERBOSE=1          show colcon's full setup.py output
#   PSR_TEST_TOOLS=1       (make test) install gcc, clang and cppcheck when missing
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

PKG=pneumatic_suspension_ros
VENV="$ROOT/.venv"
VPY="$VENV/bin/python"
PSR_EXPLICIT_PYTHON="${PYTHON:-}"
PYTHON="${PYTHON:-python3}"
REQ_STAMP="$VENV/.psr-requirements.sha256"
BUILD_STAMP="$ROOT/install/.psr-build.sha256"
T0=$SECONDS

log() { printf '[setup_env] %s\n' "$*"; }
die() { printf '[setup_env] ERROR: %s\n' "$*" >&2; exit 1; }

# One setup at a time (e.g. two `make test` in parallel).
if command -v flock >/dev/null 2>&1; then
    exec 9>"$ROOT/.setup_env.lock"
    flock 9
fi

# ---------------------------------------------------------------- interpreter
command -v "$PYTHON" >/dev/null 2>&1 \
    || die "'$PYTHON' not found. Install Python >= 3.11 (Debian: apt-get install python3 python3-venv)."
"$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
    || die "$("$PYTHON" -V 2>&1) is too old: Python >= 3.11 is required (set PYTHON=python3.X)."

as_root() {
    if [ "$(id -u)" -eq 0 ]; then "$@"
    elif command -v sudo >/dev/null 2>&1; then sudo "$@"
    else return 1
    fi
}

# Debian/Ubuntu split venv/ensurepip out of the interpreter (python3-venv).
ensure_venv_module() {
    "$PYTHON" -c 'import venv, ensurepip' 2>/dev/null && return 0
    command -v apt-get >/dev/null 2>&1 \
        || die "'$PYTHON -m venv' is unavailable (no ensurepip); install your distribution's venv package."
    local ver
    ver="$("$PYTHON" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')"
    log "python venv/ensurepip missing: apt-get install python3-venv python${ver}-venv"
    export DEBIAN_FRONTEND=noninteractive
    as_root apt-get install -y --no-install-recommends python3-venv "python${ver}-venv" \
        || { as_root apt-get update && as_root apt-get install -y --no-install-recommends \
                 python3-venv "python${ver}-venv"; } \
        || die "could not install python3-venv (need root or sudo): apt-get install python3-venv"
    "$PYTHON" -c 'import venv, ensurepip' 2>/dev/null || die "ensurepip still unavailable for $PYTHON"
}

# ----------------------------------------------------------------------- venv
if [ -x "$VPY" ] && ! "$VPY" -c 'import sys' >/dev/null 2>&1; then
    log "existing .venv is broken (its interpreter does not run); recreating it"
    rm -rf "$VENV"
fi
py_version() { "$1" -c 'import sys; print("%d.%d" % sys.version_info[:2])'; }
if [ -n "${PSR_EXPLICIT_PYTHON:-}" ] && [ -x "$VPY" ] \
        && [ "$(py_version "$VPY")" != "$(py_version "$PYTHON")" ]; then
    log ".venv has Python $(py_version "$VPY"), PYTHON=$PYTHON is $(py_version "$PYTHON"): recreating it"
    rm -rf "$VENV"
fi
if [ ! -x "$VPY" ]; then
    ensure_venv_module
    log "creating .venv with $("$PYTHON" -V 2>&1) ($(command -v "$PYTHON"))"
    rm -rf "$VENV"
    "$PYTHON" -m venv "$VENV" || { rm -rf "$VENV"; die "python -m venv failed"; }
fi

# Hash of what the venv is made from: requirements and the exact interpreter.
req_hash="$( { cat requirements.txt; "$VPY" -VV; } | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$REQ_STAMP" 2>/dev/null || true)" != "$req_hash" ]; then
    log "installing requirements.txt into .venv (pip)"
    pip_opts=(--disable-pip-version-check --no-input)
    if [ -n "${CI:-}" ] || [ ! -t 1 ]; then pip_opts+=(--progress-bar off); fi
    "$VPY" -m pip install "${pip_opts[@]}" -r requirements.txt
    rm -f "$BUILD_STAMP"  # new tools or interpreter: rebuild the package too
    printf '%s\n' "$req_hash" > "$REQ_STAMP"
else
    log "requirements up to date (.venv)"
fi

# ---- the C toolchain: gcc builds ecu_controller; clang and cppcheck check the ECU library
# PSR_TEST_TOOLS=1 (`make test`): whatever is missing is installed as root, as the venv
# module is; without root one line says which tests will fail. Without it (make setup,
# make run) nothing is installed: no compiler means no ecu_controller, one line why.
if [ "${PSR_TEST_TOOLS:-0}" = 1 ]; then
    missing_tools=()
    for tool in gcc clang cppcheck; do
        command -v "$tool" >/dev/null 2>&1 || missing_tools+=("$tool")
    done
    if [ "${#missing_tools[@]}" -gt 0 ]; then
        if command -v apt-get >/dev/null 2>&1 && { [ "$(id -u)" -eq 0 ] || command -v sudo >/dev/null 2>&1; }; then
            log "installing ${missing_tools[*]} (the ECU library's builds and checks, test/test_ecu_law.py)"
            export DEBIAN_FRONTEND=noninteractive
            { as_root apt-get install -y --no-install-recommends "${missing_tools[@]}" \
                || { as_root apt-get update \
                     && as_root apt-get install -y --no-install-recommends "${missing_tools[@]}"; }; } \
                >/dev/null 2>&1 || die "could not install ${missing_tools[*]}: apt-get install ${missing_tools[*]}"
        else
            log "missing ${missing_tools[*]}: the ECU tests will fail (apt-get install ${missing_tools[*]})"
        fi
    fi
fi

# ---------------------------------------------------------------------- build
# Everything that ends up in install/: the package's files, the build inputs,
# the tools (req_hash) and the absolute paths baked into shebangs/setup scripts.
build_inputs=(setup.py setup.cfg package.xml resource "$PKG" config ecu)
build_hash="$( {
    printf '%s\n' "$ROOT" "$req_hash" "${PSR_SYMLINK_INSTALL:-0}"
    # a compiler installed since the last build builds ecu_controller now
    command -v cc gcc clang 2>/dev/null || true
    for p in "${build_inputs[@]}"; do
        if [ -e "$p" ]; then
            find "$p" -type f ! -name '*.py[co]' ! -path '*/__pycache__/*' ! -name 'API_*.txt' -print0
        fi
    done | LC_ALL=C sort -z | xargs -0 -r sha256sum
} | sha256sum | cut -d' ' -f1)"

if [ -z "${PSR_FORCE_BUILD:-}" ] && [ -f "install/$PKG/share/$PKG/package.xml" ] \
        && [ "$(cat "$BUILD_STAMP" 2>/dev/null || true)" = "$build_hash" ]; then
    log "install/ up to date"
else
    log "colcon build -> install/$PKG"
    # A clean build every time (~2 s): copy installs never delete files that
    # left the source tree, and switching --symlink-install needs a clean tree.
    rm -rf build install
    colcon_args=(build --paths "$ROOT" --build-base build --install-base install)
    if [ "${PSR_SYMLINK_INSTALL:-0}" = 1 ]; then colcon_args+=(--symlink-install); fi
    if [ -n "${PSR_VERBOSE:-}" ]; then colcon_args+=(--event-handlers console_direct+); fi
    # Isolated from the caller's shell: no underlay workspace gets chained into
    # install/setup.*, no foreign PYTHONPATH leaks into setup.py; byte-compiling
    # the install is allowed (else setuptools warns on stderr when it is off).
    env -u AMENT_PREFIX_PATH -u COLCON_PREFIX_PATH -u CMAKE_PREFIX_PATH -u PYTHONPATH \
        -u _ROS_WHEELS_BOOTSTRAP_COMPLETE -u PYTHONDONTWRITEBYTECODE \
        PATH="$VENV/bin:$PATH" \
        "$VENV/bin/colcon" --log-base log "${colcon_args[@]}" \
        || die "colcon build failed (its stderr is above; full log: log/latest_build/$PKG/)"
    [ -f "install/$PKG/share/ament_index/resource_index/packages/$PKG" ] \
        || die "colcon build did not install the ament index marker"
    [ -f "install/$PKG/share/$PKG/hook/ament_prefix_path.dsv" ] \
        || die "colcon did not build $PKG as ament_python (does package.xml parse? see log/latest_build/)"
    printf '%s\n' "$build_hash" > "$BUILD_STAMP"
fi
# ecu_controller: built by setup.py, or (no C compiler) the one line why not
if [ -f "install/$PKG/lib/$PKG/ecu_controller.missing" ]; then
    log "$(cat "install/$PKG/lib/$PKG/ecu_controller.missing")"
elif [ -x "install/$PKG/lib/$PKG/ecu_controller" ]; then
    log "ecu_controller (native controller, C on rcl) in install/$PKG/lib/$PKG"
fi

# The offline CLI on the venv's PATH (node executables stay in lib/$PKG, as in ROS),
# usable after a bare `source .venv/bin/activate`. Not a link to lib/'s script: that
# one finds its entry point through the install's metadata, which only
# install/setup.bash puts on PYTHONPATH (PackageNotFoundError without it). Instead a
# small launcher that puts the PYTHONPATH entries install/setup.bash would add
# (asked from setup.bash itself, so copy and --symlink-install layouts both work)
# in front of sys.path and runs lib/'s script. No pip install into the venv: that
# would add a second copy of the package and put the seven node executables on PATH.
cli="$ROOT/install/$PKG/lib/$PKG/pneumatic-suspension"
launcher="$VENV/bin/pneumatic-suspension"
rm -f "$launcher"  # also an older link: writing through it would overwrite lib/'s script
if [ -e "$cli" ]; then
    install_pythonpath="$(env -u PYTHONPATH -u AMENT_PREFIX_PATH -u COLCON_PREFIX_PATH \
        bash -c 'set +u; . "$1/install/setup.bash" >/dev/null && printf %s "${PYTHONPATH:-}"' \
        _ "$ROOT")" || die "sourcing install/setup.bash failed"
    [ -n "$install_pythonpath" ] || die "install/setup.bash sets no PYTHONPATH: cannot write $launcher"
    "$VPY" - "$launcher" "$cli" "$install_pythonpath" <<'PY' || die "could not write $launcher"
import os
import sys

launcher, cli, pythonpath = sys.argv[1:]
paths = [p for p in pythonpath.split(os.pathsep) if p]
text = f'''#!{sys.executable}
"""pneumatic-suspension from the colcon install, with or without it sourced.

Written by scripts/setup_env.sh: puts the PYTHONPATH entries of install/setup.bash
first on sys.path, then runs {cli}.
"""
import os
import runpy
import sys

CLI = {cli!r}
PATHS = {paths!r}
missing = [p for p in [CLI, *PATHS] if not os.path.exists(p)]
if missing:
    sys.exit(f"pneumatic-suspension: {{missing[0]}} is missing; run `make setup`")
sys.path[:] = PATHS + [p for p in sys.path if p not in PATHS]
runpy.run_path(CLI, run_name="__main__")
'''
tmp = f"{launcher}.tmp{os.getpid()}"
with open(tmp, "w", encoding="utf-8") as f:
    f.write(text)
os.chmod(tmp, 0o755)
os.replace(tmp, launcher)
PY
fi

# ---- BEGIN HIL: iproute2 for the network-namespace tests (docs/HIL.md) ----------------
# test/test_hil_netns.py needs `ip netns` (and root); without it those tests skip with
# the reason. Installed only as root (no sudo prompt inside `make test`).
if ! command -v ip >/dev/null 2>&1; then
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
        log "installing iproute2 (ip netns, for test/test_hil_netns.py)"
        export DEBIAN_FRONTEND=noninteractive
        { apt-get install -y --no-install-recommends iproute2 \
            || { apt-get update && apt-get install -y --no-install-recommends iproute2; }; } \
            >/dev/null 2>&1 || log "could not install iproute2: the netns tests will skip"
    else
        log "no 'ip' (iproute2): the netns tests will skip (as root: apt-get install iproute2)"
    fi
fi
# ---- END HIL ---------------------------------------------------------------------------

n_exe="$(find "install/$PKG/lib/$PKG" -maxdepth 1 -type f -perm -u+x 2>/dev/null | wc -l)"
log "ready in $((SECONDS - T0)) s: $n_exe executables in install/$PKG/lib/$PKG; use: source scripts/env.sh"
