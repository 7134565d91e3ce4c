"""The two operating-system calls every robot process makes first, as
`swarm_transport::sys` makes them for `swarm-agent`."""

import ctypes
import os

PR_SET_PDEATHSIG = 1
SIGKILL = 9
#: close_range(2) on x86-64 and aarch64.
SYS_CLOSE_RANGE = 436


def close_inherited_fds():
    """Closes every descriptor above stderr: iceoryx2 0.10 opens its files
    without O_CLOEXEC, so a child inherits its parent's."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.syscall(SYS_CLOSE_RANGE, ctypes.c_uint(3), ctypes.c_uint(0xFFFF_FFFF), ctypes.c_uint(0)) == 0:
        return
    # A kernel before 5.9: the descriptors this process has, one by one.
    for name in os.listdir("/proc/self/fd"):
        if int(name) > 2:
            try:
                os.close(int(name))
            except OSError:
                pass


def die_with_parent(parent):
    """Asks the kernel to SIGKILL this process when its parent dies, then
    checks the parent is still `parent` (it may have died before)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, ctypes.c_ulong(SIGKILL), 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG)")
    now = os.getppid()
    if now != parent:
        raise RuntimeError(f"parent {parent} is gone (parent is now {now})")
