"""Start an IPython kernel for graded student code, fenced off from everything else.

Run by jupyter_client as the kernel command of the grading kernelspec (see worker.py)::

    python -I sandbox.py SETTINGS.json CONNECTION_FILE [KERNEL_ARGS ...]

It runs as the grader's user; what it does before becoming the kernel:

1. ``RLIMIT_AS`` caps the address space (the per-submission memory limit), ``RLIMIT_NPROC``
   the number of processes and ``RLIMIT_FSIZE`` the size of any file written.
2. When the grader is root (as in CI containers):
   - new mount and PID namespaces: the instructor's folders (solutions, submissions, the
     gradebook, the output and the whole grading work area) are covered by empty
     file systems, ``/tmp`` is private, and ``/proc`` shows only the kernel's own processes;
     only the submission's own working folder is mounted back, at its usual path;
   - the kernel then runs as an unprivileged user (``nobody`` by default).
   Without root none of this is possible and the kernel runs as the grader's user, in its
   temporary working folder (reported as reduced isolation by the grader).
3. Each process dies with its parent (``PR_SET_PDEATHSIG``), and when the namespace's first
   process dies, every process the student started dies with it.

Why ctypes and not bubblewrap (``bwrap``, Debian's ``bubblewrap``): both make the same mount and
PID namespaces, but the kernel must end up as a real unprivileged user. Run by root, bwrap
gives another uid only inside a new *user* namespace, where ``nobody`` is root outside: tried
here (bwrap 0.8.0, ``--unshare-user --uid 65534``), a shell started so as "nobody" read ``/etc/shadow``
and listed ``/root``, which the fixture student ``snoop`` of tests/test_grading.py must find closed.
Started as ``nobody`` instead, bwrap needs unprivileged user namespaces, which hardened hosts
turn off (the grader could not count on them). The calls below need
only root, and the hostile-submission tests (every ``snoop`` attempt blocked, uid 65534) pass.

Only the standard library is used: this file runs before any student code, on every kernel
start, and must start fast. The grader asks it two things before any kernel starts:
:func:`can_fence` (may it fence here?) and :func:`hidden_paths` (what to cover).
"""

import ctypes
import json
import os
import resource
import signal
import sys

# The Linux constants these calls take, by their names in the C headers (the standard library
# has os.unshare and os.CLONE_* only from Python 3.12 on).
CLONE_NEWNS = 0x00020000  # <sched.h>: a new mount namespace
CLONE_NEWPID = 0x20000000  # <sched.h>: a new PID namespace (for the next child)
MS_NOSUID = 1 << 1  # <sys/mount.h>: ignore set-user-id bits
MS_NODEV = 1 << 2  # <sys/mount.h>: no device files
MS_NOEXEC = 1 << 3  # <sys/mount.h>: no programs run from it
MS_BIND = 1 << 12  # <sys/mount.h>: mount an existing folder at another place
MS_REC = 1 << 14  # <sys/mount.h>: with everything mounted below it
MS_PRIVATE = 1 << 18  # <sys/mount.h>: mounts made here do not reach other namespaces
PR_SET_PDEATHSIG = 1  # <sys/prctl.h>: the signal this process gets when its parent dies

libc = ctypes.CDLL(None, use_errno=True)


def _check(result, what):
    if result != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"{what}: {os.strerror(err)}")


def mount(source, target, fstype, flags, data=""):
    _check(libc.mount(source.encode(), target.encode(), fstype.encode() if fstype else None,
                      flags, data.encode() if data else None), f"mount {target}")


def set_limits(settings):
    mb = 1024 * 1024
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # a crash leaves no core file
    # writing past the file size limit raises an OSError in the cell instead of killing it
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    if settings.get("memory_mb"):
        limit = int(settings["memory_mb"]) * mb
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    if settings.get("max_processes"):
        limit = int(settings["max_processes"])
        resource.setrlimit(resource.RLIMIT_NPROC, (limit, limit))
    if settings.get("max_file_mb"):
        limit = int(settings["max_file_mb"]) * mb
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def closed_ancestor(path):
    """The first folder on the way to ``path`` that other users may not enter, or None."""
    parts = os.path.abspath(path).split(os.sep)[1:]
    for i in range(1, len(parts) + 1):
        folder = os.sep + os.path.join(*parts[:i])
        if not os.stat(folder).st_mode & 0o001:
            return folder
    return None


def _under(path, folders):
    return any(path == f or path.startswith(f.rstrip("/") + "/") for f in folders)


def fence_file_system(settings):
    """Cover the instructor's folders; give back only what the kernel needs.

    Covered: ``/tmp`` and the folders in ``settings["hide"]``. Given back at their usual
    paths: the working folder and the folders in ``settings["reveal"]`` (the Python
    installation and the pgcourse package, which may sit inside a covered course checkout).
    A revealed folder may also sit in a folder the unprivileged user cannot enter (pyenv
    under ``/root``): that folder is covered too, so that only the installation shows in it.
    """
    workdir = os.getcwd()
    reveal = settings.get("reveal", [])
    covers = ["/tmp", *settings.get("hide", [])]
    covers += [top for top in map(closed_ancestor, reveal) if top]
    give_back = {p: os.open(p, os.O_RDONLY) for p in [workdir, *reveal] if _under(p, covers)}
    mount("none", "/", None, MS_REC | MS_PRIVATE)
    mount("tmpfs", "/tmp", "tmpfs", MS_NOSUID | MS_NODEV, "mode=1777,size=256m")
    for path in covers[1:]:
        if os.path.isdir(path):  # not there: already under an earlier cover
            mount("tmpfs", path, "tmpfs", MS_NOSUID | MS_NODEV, "mode=0755,size=1m")
    for path, fd in give_back.items():
        os.makedirs(path, exist_ok=True)
        mount(f"/proc/self/fd/{fd}", path, None, MS_BIND | MS_REC)
        os.close(fd)
    # a /proc of this PID namespace only: other kernels and the grader are not visible
    mount("proc", "/proc", "proc", MS_NOSUID | MS_NODEV | MS_NOEXEC)
    os.chdir(workdir)


def drop_privileges(uid, gid, paths):
    for path in paths:
        os.chown(path, uid, gid)
    os.setgroups([])
    os.setgid(gid)
    os.setuid(uid)


def kernel_environment(settings, home):
    """A small environment: nothing that points at the instructor's files."""
    env = {k: v for k, v in os.environ.items() if k in ("LANG", "LC_ALL", "NBGRADER_EXECUTION", "TZ")}
    env.update(
        PATH=os.path.dirname(sys.executable) + ":/usr/local/bin:/usr/bin:/bin",
        HOME=home,
        IPYTHONDIR=os.path.join(home, ".ipython"),
        MPLCONFIGDIR=os.path.join(home, ".matplotlib"),
        MPLBACKEND="agg",
        PGCOURSE_QUIET="1",
        PYTHONHASHSEED="0",
        PYTHONDONTWRITEBYTECODE="1",
        OMP_NUM_THREADS="1",
        MKL_NUM_THREADS="1",
    )
    env.update(settings.get("env", {}))
    return env


def die_with_parent():
    _check(libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL), "prctl")


def wait_for(child):
    """In the parent: wait for ``child`` (reaping any orphan meanwhile), exit with its status.
    In the child (``child == 0``): return.

    jupyter_client interrupts the kernel by signalling the whole process group: the
    waiting parents ignore SIGINT, the kernel gets it.
    """
    if child == 0:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        return
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        pid, status = os.wait()
        if pid == child:
            code = os.waitstatus_to_exitcode(status)
            os._exit(code if code >= 0 else 128 - code)


def main(settings_file, connection_file, *extra_args):
    with open(settings_file) as f:
        settings = json.load(f)
    with open(connection_file, "rb") as f:  # read now: it may be in a folder hidden below
        connection = f.read()
    fenced = settings.get("fence", True) and os.geteuid() == 0
    die_with_parent()
    if fenced:
        _check(libc.unshare(CLONE_NEWNS | CLONE_NEWPID), "unshare")
        # This process stays outside, for jupyter_client; its first child is PID 1 of the new
        # namespace, a root-owned "init" that starts the kernel and waits. (The kernel itself
        # is not PID 1, so that it can be killed like any process, also by itself.)
        wait_for(os.fork())
        die_with_parent()
        home = "/tmp/home"
        fence_file_system(settings)
        os.makedirs(home)
        wait_for(os.fork())
    else:
        home = os.path.join(os.getcwd(), ".home")
        os.makedirs(home, exist_ok=True)

    # the kernel reads its connection file after dropping privileges: give it its own copy
    own_connection = os.path.join(home, "kernel.json")
    fd = os.open(own_connection, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.write(fd, connection)
    os.close(fd)
    if fenced:
        drop_privileges(settings.get("uid", 65534), settings.get("gid", 65534),
                        [home, own_connection, os.getcwd()])
    set_limits(settings)
    die_with_parent()  # again: setuid cleared it
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", own_connection,
            "--HistoryManager.hist_file=:memory:", *settings.get("kernel_args", []), *extra_args]
    os.execve(sys.executable, argv, kernel_environment(settings, home))


def probe():
    """Exit 0 if this process may make the namespaces and mounts used above."""
    _check(libc.unshare(CLONE_NEWNS | CLONE_NEWPID), "unshare")
    mount("none", "/", None, MS_REC | MS_PRIVATE)
    mount("tmpfs", "/tmp", "tmpfs", MS_NOSUID | MS_NODEV, "size=1m")


def can_fence() -> bool:
    """Whether kernels can be fenced off here: root, allowed to make namespaces."""
    import subprocess

    if os.geteuid() != 0:
        return False
    return subprocess.run([sys.executable, "-I", os.path.abspath(__file__), "--probe"],
                          capture_output=True).returncode == 0


def hidden_paths(paths) -> list:
    """The folders to cover in the kernel's view of the file system.

    The given ones (solutions, submissions, output, work area) and, when pgcourse runs from
    a checkout of the course (``pip install -e``), the whole checkout: its ``.git`` holds
    every version of the solutions. The sandbox gives back the package and the Python
    environment inside it.
    """
    from pathlib import Path

    folders = [Path(p).resolve() for p in paths]
    checkout = Path(__file__).resolve().parents[2]
    if (checkout / "pyproject.toml").exists():
        folders.append(checkout)
    return sorted({str(p.parent if p.is_file() else p) for p in folders})


if __name__ == "__main__":
    if sys.argv[1:] == ["--probe"]:
        probe()
    else:
        main(*sys.argv[1:])
