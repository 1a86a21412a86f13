"""Compile ecu_controller (ecu/node/*.c + the psr_ecu library, ecu/src/*.c) against rcl.

Run by setup.py's install and develop commands (so `make setup` and the
package's own `colcon build` both build it), or by hand:
``python ecu/node/build.py --out build/ecu_controller``.

Where rcl comes from (docs/ECU.md, "Building (venv and real Jazzy)"):

- the PyPI wheels: the interpreter running this (the .venv) has
  ``include/rcl/rcl/rcl.h``; the wheels' libraries were laid out by
  auditwheel, so every ``site-packages/*.libs`` folder goes in as
  ``-Wl,-rpath-link`` and ``-Wl,-rpath`` with ``--disable-new-dtags`` (the
  transitive libraries find each other at run time), and ``-lpython3.X``
  (librmw_dds_common's type support refers to Python symbols);
- a sourced ROS 2 distribution: the first ``AMENT_PREFIX_PATH`` prefix that
  has ``include/rcl/rcl/rcl.h``, with every prefix's include/ and lib/.

Imported by setup.py before the package is importable: standard library only.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import sysconfig
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
ECU = HERE.parent
#: what the node links, beyond the compiler's own libraries
ROS_LIBS = (
    "rcl", "rcl_lifecycle", "rcl_yaml_param_parser", "rcutils", "rmw", "rosidl_runtime_c",
    "sensor_msgs__rosidl_typesupport_c", "sensor_msgs__rosidl_generator_c",
    "diagnostic_msgs__rosidl_typesupport_c", "diagnostic_msgs__rosidl_generator_c",
    "rcl_interfaces__rosidl_typesupport_c", "rcl_interfaces__rosidl_generator_c",
    "lifecycle_msgs__rosidl_typesupport_c", "lifecycle_msgs__rosidl_generator_c",
    "std_msgs__rosidl_generator_c", "geometry_msgs__rosidl_generator_c",
    "builtin_interfaces__rosidl_generator_c",
)
#: the warnings the library is held to, and no fused multiply-add (bit-exact with Python)
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off")
#: the one line for a machine without a C compiler (setup, run_suite --controller ecu)
NO_COMPILER = ("ecu_controller not built: no C compiler (cc, gcc or clang) on PATH; "
               "install one (Debian/Ubuntu: apt-get install gcc) and run make setup again")


class BuildError(RuntimeError):
    """The C build failed (a compiler is present: never a silent fall-back)."""


@dataclass
class RosPrefix:
    """Where rcl's headers and libraries are, and how to link them."""

    kind: str  # "wheels" or "ament"
    include_dirs: list[Path] = field(default_factory=list)
    lib_dirs: list[Path] = field(default_factory=list)
    rpath_dirs: list[Path] = field(default_factory=list)
    extra_ldflags: list[str] = field(default_factory=list)
    extra_libs: list[str] = field(default_factory=list)

    def describe(self) -> str:
        where = self.lib_dirs[0].parent if self.lib_dirs else "?"
        return f"rcl from the {'PyPI wheels' if self.kind == 'wheels' else 'ROS 2 install'} in {where}"


def find_compiler(env: dict[str, str] | None = None) -> str | None:
    """$CC if set (it must exist), else cc, gcc or clang on PATH."""
    env = dict(os.environ if env is None else env)
    path = env.get("PATH", os.defpath)
    wanted = env.get("CC", "").split()
    if wanted:
        return shutil.which(wanted[0], path=path)
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name, path=path)
        if found:
            return found
    return None


def _package_includes(include: Path) -> list[Path]:
    """include/<pkg>/ of every package (the ROS 2 layout since Humble: <pkg>/<pkg>/x.h)."""
    return sorted(p for p in include.iterdir() if p.is_dir()) if include.is_dir() else []


def find_ros(env: dict[str, str] | None = None, prefix: Path | None = None) -> RosPrefix:
    """The wheels of this interpreter's venv, else the sourced distribution."""
    env = dict(os.environ if env is None else env)
    # the interpreter's venv: sys.prefix, unless a build tool moved it (colcon's install
    # step runs with the install prefix there), then the interpreter's own folder
    venvs = [Path(prefix)] if prefix is not None else [
        Path(sys.prefix), *([Path(env["VIRTUAL_ENV"])] if env.get("VIRTUAL_ENV") else []),
        Path(sys.executable).parent.parent]
    venv = next((v for v in venvs if (v / "include" / "rcl" / "rcl" / "rcl.h").is_file()),
                venvs[0])
    if (venv / "include" / "rcl" / "rcl" / "rcl.h").is_file():
        ver = f"{sys.version_info[0]}.{sys.version_info[1]}"
        site = venv / "lib" / f"python{ver}" / "site-packages"
        libs = sorted(site.glob("*.libs"))
        pylib = sysconfig.get_config_var("LIBDIR") or ""
        extra = [f"-Wl,-rpath-link,{d}" for d in libs] + ["-Wl,--disable-new-dtags"]
        if pylib:
            extra += [f"-L{pylib}", f"-Wl,-rpath,{pylib}"]
        return RosPrefix("wheels", _package_includes(venv / "include"), [venv / "lib"],
                         [venv / "lib", *libs], extra,
                         ["-Wl,--no-as-needed", f"-lpython{ver}", "-Wl,--as-needed"])
    prefixes = [Path(p) for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    with_rcl = [p for p in prefixes if (p / "include" / "rcl" / "rcl" / "rcl.h").is_file()]
    if not with_rcl:
        raise BuildError(
            "ecu_controller: rcl's headers not found: neither this Python's venv "
            f"({venv}/include/rcl, the PyPI wheels of requirements.txt) nor a sourced ROS 2 "
            "distribution (AMENT_PREFIX_PATH with include/rcl/rcl/rcl.h)")
    includes: list[Path] = []
    libs_dirs: list[Path] = []
    for p in [with_rcl[0], *[q for q in prefixes if q != with_rcl[0]]]:
        includes += _package_includes(p / "include")
        if (p / "lib").is_dir():
            libs_dirs.append(p / "lib")
    return RosPrefix("ament", includes, libs_dirs, libs_dirs, [])


def sources() -> list[Path]:
    """The node's and the library's C files (what the build stamp hashes too)."""
    return sorted((ECU / "src").glob("*.c")) + sorted(HERE.glob("*.c"))


def command(cc: str, ros: RosPrefix, out: Path, real: str = "double",
            srcs: list[Path] | None = None) -> list[str]:
    """The one compile-and-link command (of the node, or of `srcs` on the same rcl)."""
    args = [cc, *CFLAGS, f"-I{ECU / 'include'}", f"-I{ECU / 'src'}", f"-I{HERE}"]
    if real != "double":
        args.append(f"-DPSR_ECU_REAL={real}")
    args += [f"-I{d}" for d in ros.include_dirs]
    args += [str(s) for s in (sources() if srcs is None else srcs)]
    args += ["-o", str(out)]
    args += [f"-L{d}" for d in ros.lib_dirs]
    args += [f"-Wl,-rpath,{d}" for d in ros.rpath_dirs]
    args += ros.extra_ldflags
    args += [f"-l{lib}" for lib in ROS_LIBS] + ros.extra_libs + ["-lm"]
    return args


def build(out: Path, env: dict[str, str] | None = None, verbose: bool = False) -> str | None:
    """Compile ecu_controller into `out`; None when built, NO_COMPILER when there is no
    compiler (the Python suite stays usable). BuildError when a compiler failed."""
    cc = find_compiler(env)
    if cc is None:
        return NO_COMPILER
    ros = find_ros(env)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    cmd = command(cc, ros, tmp)
    if verbose:
        print(" ".join(cmd), file=sys.stderr)
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise BuildError(f"ecu_controller: the C build failed ({Path(cc).name} exit "
                         f"{proc.returncode}; {ros.describe()}):\n{proc.stderr.strip()}")
    os.replace(tmp, out)
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="the executable to write")
    p.add_argument("--verbose", action="store_true", help="print the compiler command")
    args = p.parse_args(argv)
    try:
        note = build(args.out, verbose=args.verbose)
    except BuildError as exc:
        print(exc, file=sys.stderr)
        return 1
    if note:
        print(note, file=sys.stderr)
        return 3
    print(f"ecu_controller: built {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
