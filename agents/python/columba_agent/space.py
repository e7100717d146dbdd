"""The namespace of one run (``transport/src/ipc.rs``, ``RunSpace``): its iceoryx2 prefix and
root path, the service and node names, and the run's secret. Needs no iceoryx2."""
from __future__ import annotations

import os
import re
import stat
from typing import List

from . import wire

#: The environment variable in which the host hands the secret to the agents it spawns.
SECRET_ENV = "COLUMBA_RUN_SECRET"
#: The run's secret, in its root.
SECRET_FILE = "secret"
#: The lock file a host holds while the run's id is claimed, in its root.
LOCK_FILE = "run.lock"

_RUN_ID = re.compile(r"^[A-Za-z0-9_-]{1,24}$")


class RunSpace:
    """Where run ``run_id``'s shared memory and files live, and its services' names."""

    def __init__(self, run_id: str):
        if not isinstance(run_id, str) or not _RUN_ID.match(run_id):
            raise ValueError(f"invalid run id `{run_id}`: use 1 to 24 letters, digits, `-` or `_`")
        self.run_id = run_id
        #: Prefix of every shared-memory object (``/dev/shm/<prefix>…``): iceoryx2's global.prefix.
        self.prefix = f"cb_{run_id}_"
        #: iceoryx2's global.root_path (node and service files).
        self.root = f"/dev/shm/cb-{run_id}/"

    @property
    def root_dir(self) -> str:
        """The root without its trailing ``/`` (through which a link would be followed)."""
        return self.root.rstrip("/")

    def view_service(self, agent: int) -> str:
        return f"columba/{self.run_id}/agent/{agent}/view"

    def cmd_service(self, agent: int) -> str:
        return f"columba/{self.run_id}/agent/{agent}/cmd"

    def wake_service(self, agent: int) -> str:
        return f"columba/{self.run_id}/agent/{agent}/wake"

    def done_service(self, agent: int) -> str:
        return f"columba/{self.run_id}/agent/{agent}/done"

    def info_service(self) -> str:
        return f"columba/{self.run_id}/info"

    @staticmethod
    def agent_node(agent: int) -> str:
        return f"columba-agent-{agent}"

    def claimed(self) -> bool:
        """Whether a host has claimed the run: its root holds the lock file."""
        try:
            return stat.S_ISREG(os.lstat(os.path.join(self.root_dir, LOCK_FILE)).st_mode)
        except OSError:
            return False

    def secret_path(self) -> str:
        return os.path.join(self.root_dir, SECRET_FILE)

    def read_secret(self) -> bytes:
        """The run's secret from its file (see :func:`read_secret_file`)."""
        return read_secret_file(self.secret_path())

    def _is_own_shm_name(self, name: str) -> bool:
        rest = name[len(self.prefix):] if name.startswith(self.prefix) else None
        if rest is None:
            return False
        hashed = len(rest) > 40 and all(c in "0123456789abcdefABCDEF" for c in rest[:40]) and rest[40] not in "0123456789abcdefABCDEF"
        return hashed or rest == "uds.sock"

    def leftovers(self) -> List[str]:
        """Files of this run on disk: ``/dev/shm/<prefix>*`` iceoryx2 objects and the root."""
        out = []
        try:
            names = os.listdir("/dev/shm")
        except OSError:
            names = []
        for n in sorted(names):
            if self._is_own_shm_name(n):
                out.append(os.path.join("/dev/shm", n))
        if os.path.lexists(self.root_dir):
            out.append(self.root_dir)
        return out

    def check_global_mgmt(self) -> None:
        """Refuses iceoryx2's management file of the run when it is a link or another user's
        (planted, it would let that user break every node of the run)."""
        me = os.geteuid()
        for p in self.leftovers():
            if not p.endswith(".global_mgmt"):
                continue
            try:
                m = os.lstat(p)
            except OSError:
                continue
            if not stat.S_ISREG(m.st_mode) or m.st_uid != me:
                what = f"a file of uid {m.st_uid}" if stat.S_ISREG(m.st_mode) else "not a regular file"
                raise PermissionError(
                    f"iceoryx2's management file of run `{self.run_id}`, {p}, is {what}: remove it or use another run id"
                )


def read_secret_file(path: str) -> bytes:
    """Reads a secret file: never through a link, this user's, readable by nobody else, 32 hex
    digits. Raises ``OSError`` or ``ValueError`` with a sentence naming the file."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError as e:
        raise OSError(e.errno, f"the run's secret {path}: {e.strerror}") from None
    try:
        m = os.fstat(fd)
        if m.st_uid != os.geteuid() or m.st_mode & 0o077:
            raise PermissionError(
                f"{path}: a secret must be yours and readable by you only (uid {m.st_uid}, mode {m.st_mode & 0o777:o})"
            )
        data = os.read(fd, 128)
    finally:
        os.close(fd)
    try:
        return wire.parse_secret(data)
    except ValueError:
        raise ValueError(f"{path}: not a run secret (32 hex digits)") from None
