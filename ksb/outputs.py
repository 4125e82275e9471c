"""Output files: checked before the work, written atomically, stale temporaries removed.

* :func:`check` -- before a tool does any work, each output it will write
  is checked: its directory exists and can be written (a file is created
  there and removed again: the one test that also catches read-only file
  systems and, as root, nothing that root may not do), its name is not
  longer than the file system allows, and it is not an existing directory,
  device, pipe or socket (``-o /dev/null`` as root would otherwise replace
  the device by a regular file).
* :func:`same_file` -- whether two names are one file: by identity
  (``st_dev``, ``st_ino``) after following symbolic links, so that
  ``-o link.fits`` with ``link.fits -> image.fits`` is refused as an
  overwrite of the input ``image.fits``.
* :func:`atomic_output` -- a temporary file beside the output, renamed onto
  it when complete; a symbolic link given as the output is written through
  (its target is replaced, as a shell redirection would).  The temporary
  name is ``.NAME.HOST-PID-XXXXXXXX.tmp``: unique per process, and telling
  which process wrote it, so that a later run can tell a stale temporary
  (its process died: ``kill -9``, a node crash) from one still being
  written (two runs at once).
* :func:`clean_stale` -- every run that writes into a directory first
  removes the stale temporaries of this pattern there: those of a process
  of this host that no longer exists (or is a zombie: exited, not yet
  reaped).  Those of other hosts (a shared file
  system) are left alone: whether their process lives cannot be told.
"""

import contextlib
import errno
import os
import re
import socket
import stat
import tempfile
import zlib

from .errors import InputError

#: room kept in a temporary name for ``.``, ``.HOST-PID-XXXXXXXX.tmp`` and a
#: nested temporary of a temporary (an image written via its own temp name)
_TEMP_ROOM = 80


def _host():
    """8 hex digits naming this host (a CRC of its name)."""
    return f"{zlib.crc32(socket.gethostname().encode()) & 0xffffffff:08x}"


_TEMP = re.compile(r"^\..*\.(?P<host>[0-9a-f]{8})-(?P<pid>\d+)-[a-z0-9_]{8}\.tmp$")


def _name_max(directory):
    try:
        return os.pathconf(directory, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def temp_prefix(path):
    """The prefix of ``path``'s temporary names (``.NAME.HOST-PID-``), the name
    shortened where a long one would not leave room for the suffix."""
    directory, name = os.path.split(os.path.abspath(path))
    keep = max(8, _name_max(directory) - _TEMP_ROOM)
    raw = os.fsencode(name)
    if len(raw) > keep:
        name = os.fsdecode(raw[:keep])
    return f".{name}.{_host()}-{os.getpid()}-"


def _zombie(pid):
    """Whether ``pid`` has exited but not been reaped (state Z in /proc, Linux).

    A process killed with its parent (``kill -9`` to make's process group)
    stays a zombie until init reaps it, and in a container whose first
    process reaps late that can outlast the next run; it writes nothing any
    more, so its temporaries are stale.  False where /proc cannot tell.
    """
    try:
        with open(f"/proc/{int(pid)}/stat", "rb") as fh:
            stat = fh.read()
    except (OSError, ValueError):
        return False
    # "pid (command) state ...": the command may hold spaces and parentheses
    end = stat.rfind(b")")
    return end >= 0 and stat[end + 2:end + 3] == b"Z"


def _alive(pid):
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True   # another user's process (or not a pid we can ask about)
    return not _zombie(pid)


def clean_stale(directory):
    """Remove the stale temporaries (:mod:`ksb.outputs`' pattern) in ``directory``:
    those written by a process of this host that no longer runs.  Returns the
    names removed; never raises."""
    removed = []
    host = _host()
    try:
        entries = os.listdir(directory)
    except OSError:
        return removed
    for entry in entries:
        m = _TEMP.match(entry)
        if not m or m["host"] != host or _alive(int(m["pid"])):
            continue
        try:
            os.unlink(os.path.join(directory, entry))
            removed.append(entry)
        except OSError:
            pass
    return removed


def target(path):
    """The file an output name writes: symbolic links followed (a dangling
    link gives the path it points to)."""
    return os.path.realpath(os.fspath(path))


def same_file(a, b):
    """Whether the names ``a`` and ``b`` are one file (identity after resolving
    links: hard links and symbolic links included); False when either does
    not exist (then the resolved paths are compared)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return target(a) == target(b)


def _reason(exc):
    return os.strerror(exc.errno) if exc.errno else str(exc)


def _free_temp_name(full, path):
    """A temporary name of our pattern beside ``full`` that no file has: made
    and removed again, which also proves the directory writable (fitsio wants
    to create the file itself)."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix(full), suffix=".tmp",
                                   dir=os.path.dirname(full))
    except OSError as exc:
        raise InputError(f"cannot write in the output directory ({_reason(exc)})",
                         path) from None
    os.close(fd)
    os.unlink(tmp)
    return tmp


def check(path):
    """Raise :class:`~ksb.errors.InputError` naming ``path`` unless a file can be
    written there: see the module docstring.  Checks only; writes nothing but a
    probe file in the directory (removed again)."""
    path = os.fspath(path)
    if not path:
        raise InputError("an empty output file name", "-o")
    full = target(path)
    directory, name = os.path.split(full)
    if os.path.lexists(full):
        mode = os.stat(full).st_mode if os.path.exists(full) else 0
        if stat.S_ISDIR(mode):
            raise InputError("is a directory: give the output a file name", path)
        if mode and not stat.S_ISREG(mode):
            raise InputError("exists and is not a regular file (a device, pipe or socket): "
                             "give the output a file name", path)
    if not os.path.isdir(directory):
        raise InputError("output directory does not exist", path)
    limit = _name_max(directory)
    if len(os.fsencode(name)) > limit:
        raise InputError(f"file name too long ({len(os.fsencode(name))} bytes; the file "
                         f"system allows {limit})", path)
    _free_temp_name(full, path)


@contextlib.contextmanager
def atomic_output(path):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any exception (KeyboardInterrupt and SIGTERM included) the temporary
    file is removed and ``path`` is left as it was.  Stale temporaries of
    dead processes in the directory are removed first (:func:`clean_stale`).
    Errors of the operating system (a full disk, a read-only directory) are
    :class:`~ksb.errors.InputError` naming ``path``.
    """
    path = os.fspath(path)
    full = target(path)
    directory = os.path.dirname(full)
    if not os.path.isdir(directory):
        raise InputError("output directory does not exist", path)
    clean_stale(directory)
    tmp = _free_temp_name(full, path)
    try:
        yield tmp
        try:
            os.replace(tmp, full)
        except OSError as exc:
            raise InputError(f"cannot write the output ({_reason(exc)})", path) from None
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EIO):
            raise InputError(f"cannot write the output ({_reason(exc)})", path) from None
        raise
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)
