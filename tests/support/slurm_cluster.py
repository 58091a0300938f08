"""A one-node Slurm with its own munged on localhost, for tests (setup notes: docs/cluster.md).

Everything lives in one temporary folder: slurm.conf, state, spool, logs, pid files, and a private munged socket
(AuthInfo=socket=...), so the cluster touches no system configuration and does not collide with another test
cluster on the same machine (the controller and node ports are picked free). SlurmUser=root, CPUs = nproc.
`SLURM_CONF` points the client commands (sbatch, scontrol, scancel, squeue) at it.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

PACKAGES = "slurm-wlm slurmctld slurmd slurm-client munge"
BINARIES = ("munged", "slurmctld", "slurmd", "sbatch", "scontrol", "scancel", "squeue")


def missing_binaries() -> list[str]:
    extra = ["/usr/sbin", "/usr/bin"]
    path = os.pathsep.join([os.environ.get("PATH", "")] + extra)
    return [b for b in BINARIES if shutil.which(b, path=path) is None]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _which(name: str) -> str:
    return shutil.which(name, path=os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/usr/bin"]))


class SlurmCluster:
    def __init__(self, root: Path):
        self.root = Path(root)
        self.conf = self.root / "slurm.conf"
        self.munge_dir = self.root / "munge"
        self.munge_socket = self.munge_dir / "munge.sock"
        self.env = dict(os.environ, SLURM_CONF=str(self.conf))
        self.pids: dict[str, int] = {}

    # -- start ---------------------------------------------------------------------------------------------------
    def start(self, timeout: float = 30.0) -> "SlurmCluster":
        self.root.mkdir(parents=True, exist_ok=True)
        os.chmod(self.root, 0o755)
        for sub in ("state", "spool", "log"):
            (self.root / sub).mkdir(exist_ok=True)
        self._start_munged()
        cpus = os.cpu_count() or 1
        r = self.root
        self.conf.write_text(f"""# demspec test cluster (tests/support/slurm_cluster.py)
ClusterName=demspec-test
SlurmctldHost=localhost
SlurmctldPort={_free_port()}
SlurmdPort={_free_port()}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={self.munge_socket}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
MailProg=/bin/true
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc={r}/log/jobcomp.txt
StateSaveLocation={r}/state
SlurmdSpoolDir={r}/spool
SlurmctldPidFile={r}/slurmctld.pid
SlurmdPidFile={r}/slurmd.pid
SlurmctldLogFile={r}/log/slurmctld.log
SlurmdLogFile={r}/log/slurmd.log
ReturnToService=2
MinJobAge=600
NodeName=localhost NodeAddr=127.0.0.1 CPUs={cpus} State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
""")
        self._daemon("slurmctld", [_which("slurmctld"), "-f", str(self.conf)], r / "slurmctld.pid")
        self._daemon("slurmd", [_which("slurmd"), "-f", str(self.conf)], r / "slurmd.pid")
        deadline = time.monotonic() + timeout
        state = ""
        while time.monotonic() < deadline:
            proc = subprocess.run([_which("sinfo"), "-h", "-N", "-o", "%T"], env=self.env, capture_output=True,
                                  text=True)
            state = proc.stdout.strip()
            if proc.returncode == 0 and state in ("idle", "idle~"):
                return self
            time.sleep(0.3)
        self.stop()
        raise RuntimeError(f"the test Slurm node did not become idle within {timeout:.0f} s (state {state!r}); "
                           f"logs in {r / 'log'}:\n{self.tail_logs()}")

    def _start_munged(self) -> None:
        import pwd

        munge = pwd.getpwnam("munge")
        self.munge_dir.mkdir(exist_ok=True)
        os.chown(self.munge_dir, munge.pw_uid, munge.pw_gid)
        os.chmod(self.munge_dir, 0o711)            # munged wants execute permission for all on the socket's folder
        pid_file = self.munge_dir / "munged.pid"
        command = ["runuser", "-u", "munge", "--", _which("munged"), f"--socket={self.munge_socket}",
                   f"--pid-file={pid_file}", f"--log-file={self.munge_dir / 'munged.log'}",
                   f"--seed-file={self.munge_dir / 'munged.seed'}"]
        proc = subprocess.run(command, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"munged did not start: {proc.stderr.strip()}")
        self.pids["munged"] = self._read_pid(pid_file)

    def _daemon(self, name: str, command: list[str], pid_file: Path) -> None:
        proc = subprocess.run(command, env=self.env, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"{name} did not start: {proc.stderr.strip()}\n{self.tail_logs()}")
        self.pids[name] = self._read_pid(pid_file)

    @staticmethod
    def _read_pid(pid_file: Path, timeout: float = 10.0) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pid_file.is_file() and pid_file.read_text().strip():
                return int(pid_file.read_text().split()[0])
            time.sleep(0.1)
        raise RuntimeError(f"no pid file {pid_file}")

    # -- use -----------------------------------------------------------------------------------------------------
    def scontrol_job(self, job_id: str) -> dict[str, str]:
        import re

        proc = subprocess.run([_which("scontrol"), "-o", "show", "job", str(job_id)], env=self.env,
                              capture_output=True, text=True)
        return dict(m.groups() for m in re.finditer(r"(\w+)=(\S*)", proc.stdout))

    def queue(self) -> list[str]:
        proc = subprocess.run([_which("squeue"), "-h", "-o", "%i %T %j"], env=self.env, capture_output=True,
                              text=True)
        return [line for line in proc.stdout.splitlines() if line.strip()]

    def tail_logs(self, n: int = 15) -> str:
        out = []
        for name in ("slurmctld.log", "slurmd.log"):
            path = self.root / "log" / name
            if path.is_file():
                out.append(f"--- {name}\n" + "\n".join(path.read_text(errors="replace").splitlines()[-n:]))
        return "\n".join(out)

    # -- stop ----------------------------------------------------------------------------------------------------
    def stop(self, timeout: float = 15.0) -> None:
        """scontrol shutdown (controller and node daemon), then end munged; anything left is killed by its pid."""
        if self.conf.is_file():
            subprocess.run([_which("scancel"), "--user=root"], env=self.env, capture_output=True, text=True)
            subprocess.run([_which("scontrol"), "shutdown"], env=self.env, capture_output=True, text=True)
        deadline = time.monotonic() + timeout
        for name in ("slurmctld", "slurmd"):
            pid = self.pids.get(name)
            while pid and _alive(pid) and time.monotonic() < deadline:
                time.sleep(0.2)
            if pid and _alive(pid):
                os.kill(pid, signal.SIGKILL)
        pid = self.pids.get("munged")
        if pid and _alive(pid):
            os.kill(pid, signal.SIGTERM)
            end = time.monotonic() + 5
            while _alive(pid) and time.monotonic() < end:
                time.sleep(0.1)
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        self.pids.clear()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # a zombie still answers kill(0); look at its state
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False
