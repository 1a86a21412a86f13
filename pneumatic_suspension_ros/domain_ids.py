"""Exclusive ROS_DOMAIN_IDs for DDS processes started side by side on one machine.

Why: the tests (in parallel workers), the benchmarks and a second suite each
start processes that must not hear one another; a domain id held by an
flock() on a lock file shared by every caller keeps them apart without any
other coordination. No ROS import: the tests' conftest uses it before rclpy.
"""

from __future__ import annotations

import errno
import fcntl
import itertools
import os
import tempfile
from pathlib import Path

#: the ids handed out (0 left to humans; <= 101 keeps the DDS ports clear of
#: Linux's ephemeral range)
DOMAIN_ID_MIN = 1
DOMAIN_ID_MAX = 101
LOCK_DIR = Path(tempfile.gettempdir()) / "pneumatic_suspension_ros-domain-ids"
_counter = itertools.count()


def reserve_domain_id() -> tuple[int, int]:
    """(domain_id, lock_fd) of an id no other caller holds; close lock_fd to release.

    The first candidate comes from the pid and a per-process counter, so
    parallel processes start far apart and consecutive callers in one process
    do not reuse the previous id. RuntimeError when every id is held.
    """
    LOCK_DIR.mkdir(exist_ok=True)
    try:
        os.chmod(LOCK_DIR, 0o1777)  # shared by every user, like /tmp
    except PermissionError:
        pass
    span = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
    start = os.getpid() * 37 + next(_counter)
    for offset in range(span):
        domain_id = DOMAIN_ID_MIN + (start + offset) % span
        try:
            fd = os.open(LOCK_DIR / f"{domain_id}.lock", os.O_RDONLY | os.O_CREAT, 0o666)
        except PermissionError:
            continue  # another user's lock file
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                continue
            raise
        return domain_id, fd
    raise RuntimeError(f"all ROS_DOMAIN_IDs {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX} are in use")
