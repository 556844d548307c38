"""A one-node SLURM cluster on this machine, for the tests (and by hand).

``python tests/slurm_cluster.py up <dir>`` starts it and prints ``export SLURM_CONF=...``;
``python tests/slurm_cluster.py down <dir>`` stops the daemons that ``up`` started (their pids
are in ``<dir>/pids``). From Python: ``cluster = start(dir)`` ... ``cluster.stop()``.

Everything lives under ``<dir>``: a fresh munge key, munged's socket, ``slurm.conf`` (one node
named after this host, one partition ``debug``, free TCP ports), the controller's state and the
node daemon's spool, and the daemons' logs. The daemons run as root in the foreground as children
of the caller (``munged -F``, ``slurmctld -D``, ``slurmd -D``) and are stopped by their pids only;
nothing under /etc is touched. Clients find the cluster through ``SLURM_CONF``.

Needs root and Debian's ``slurmctld slurmd slurm-client munge`` (``missing()`` says what is
absent). The node claims ``cpus`` CPUs whatever the machine has (``SlurmdParameters=
config_overrides``), so a few one-CPU jobs and a two-task job fit on a two-core machine. There is no
accounting database (``sacct`` fails; submitit reads job results from its own files).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

BINARIES = ("munged", "slurmctld", "slurmd", "sinfo", "sbatch", "srun", "squeue", "scontrol")
PARTITION = "debug"


def missing() -> str | None:
    """Why a cluster cannot start here (None when it can)."""
    absent = [b for b in BINARIES if shutil.which(b) is None and not Path("/usr/sbin", b).exists()]
    if absent:
        return (
            f"SLURM is not installed ({', '.join(absent)} missing): "
            "apt-get install -y slurmctld slurmd slurm-client munge"
        )
    if os.geteuid() != 0:
        return "the test cluster's daemons run as root"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _which(name: str) -> str:
    return shutil.which(name) or str(Path("/usr/sbin", name))


def slurm_conf(root: Path, host: str, cpus: int, mem_mb: int) -> str:
    """The cluster's slurm.conf."""
    return f"""\
ClusterName=twopoint-test
SlurmctldHost={host}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={root}/munge.socket
SlurmctldPort={_free_port()}
SlurmdPort={_free_port()}
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/slurmctld.pid
SlurmdPidFile={root}/slurmd.pid
SlurmctldLogFile={root}/slurmctld.log
SlurmdLogFile={root}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SwitchType=switch/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SlurmdParameters=config_overrides
ReturnToService=2
JobRequeue=1
KillWait=5
MinJobAge=600
InactiveLimit=0
SlurmctldTimeout=30
SlurmdTimeout=30
NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} Boards=1 SocketsPerBoard=1 CoresPerSocket={cpus} ThreadsPerCore=1 RealMemory={mem_mb} State=UNKNOWN
PartitionName={PARTITION} Nodes={host} Default=YES MaxTime=INFINITE State=UP
"""


@dataclass
class Cluster:
    """A running one-node cluster: its directory, config and the daemons this process started."""

    root: Path
    conf: Path
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)

    @property
    def env(self) -> dict[str, str]:
        """The environment a client needs (``SLURM_CONF``) over this process's own."""
        return {**os.environ, "SLURM_CONF": str(self.conf)}

    def run(self, *args: str, check: bool = True) -> str:
        """A client command's stdout (``sinfo``, ``squeue``, ``scontrol`` ...)."""
        res = subprocess.run(args, env=self.env, capture_output=True, text=True, timeout=60)
        if check and res.returncode != 0:
            raise RuntimeError(f"{' '.join(args)}: rc={res.returncode}: {res.stderr.strip()}")
        return res.stdout

    def cancel_jobs(self, timeout_s: float = 20.0) -> None:
        """Kill every job of this cluster and wait until none is left: a job's processes outlive
        slurmd (slurmstepd runs them), and a stale one holds what the next cluster's job of the
        same id needs (Lightning's MASTER_PORT comes from the job id)."""

        def jobs() -> list[str]:
            return self.run("squeue", "--noheader", "--format=%i", check=False).split()

        with contextlib.suppress(Exception):
            ids = jobs()
            if not ids:
                return
            self.run("scancel", "--full", "--signal=KILL", *ids, check=False)
            self.run("scancel", *ids, check=False)
            t_end = time.monotonic() + timeout_s
            while time.monotonic() < t_end and jobs():
                time.sleep(0.5)

    def stop(self) -> None:
        """Stop this cluster's jobs, then the daemons it started (slurmd, slurmctld, munged), by
        pid."""
        if self.procs:
            self.cancel_jobs()
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=5)
        self.procs.clear()
        (self.root / "pids").unlink(missing_ok=True)


def start(root: Path, cpus: int = 4, mem_mb: int = 8000, timeout_s: float = 60.0) -> Cluster:
    """Start munged, slurmctld and slurmd under ``root``; return once ``sinfo`` shows the node
    idle. RuntimeError (with the daemons stopped) if it does not come up within ``timeout_s``."""
    why = missing()
    if why:
        raise RuntimeError(why)
    root = root.resolve()
    root.mkdir(parents=True, exist_ok=True)
    root.chmod(0o700)  # munged refuses a socket directory others can write
    for d in ("state", "spool"):
        (root / d).mkdir(exist_ok=True)
    key = root / "munge.key"
    if not key.exists():
        key.write_bytes(os.urandom(1024))
    key.chmod(0o400)
    host = socket.gethostname().split(".")[0]
    conf = root / "slurm.conf"
    conf.write_text(slurm_conf(root, host, cpus, mem_mb))
    cluster = Cluster(root, conf)
    env = cluster.env
    logs = {n: open(root / f"{n}.out", "ab") for n in ("munged", "slurmctld", "slurmd")}  # noqa: SIM115
    try:
        cluster.procs.append(
            subprocess.Popen(
                [
                    _which("munged"),
                    "-F",
                    "--force",
                    f"--key-file={key}",
                    f"--socket={root}/munge.socket",
                    f"--pid-file={root}/munged.pid",
                    f"--log-file={root}/munged.log",
                    f"--seed-file={root}/munged.seed",
                ],
                stdout=logs["munged"],
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )
        )
        _wait(lambda: (root / "munge.socket").exists(), 10, "munged", cluster)
        for name, args in (
            ("slurmctld", ["-D", "-i", "-f", str(conf)]),
            ("slurmd", ["-D", "-f", str(conf), "-N", host]),
        ):
            cluster.procs.append(
                subprocess.Popen(
                    [_which(name), *args],
                    stdout=logs[name],
                    stderr=subprocess.STDOUT,
                    env=env,
                    start_new_session=True,
                )
            )
        (root / "pids").write_text("".join(f"{p.pid}\n" for p in cluster.procs))

        def idle() -> bool:
            res = subprocess.run(
                ["sinfo", "-h", "-o", "%T"], env=env, capture_output=True, text=True, timeout=10
            )
            return res.returncode == 0 and res.stdout.strip() == "idle"

        _wait(idle, timeout_s, "the node (sinfo: idle)", cluster)
    except BaseException:
        cluster.stop()
        raise
    finally:
        for f in logs.values():
            f.close()
    return cluster


def _wait(ok: object, timeout_s: float, what: str, cluster: Cluster) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        for p in cluster.procs:
            if p.poll() is not None:
                raise RuntimeError(f"{p.args[0]} exited ({p.returncode}): {_tail(cluster.root)}")
        if ok():  # type: ignore[operator]
            return
        time.sleep(0.2)
    raise RuntimeError(f"{what} not up after {timeout_s:.0f} s: {_tail(cluster.root)}")


def _tail(root: Path) -> str:
    lines = []
    for name in ("munged.log", "slurmctld.log", "slurmd.log", "slurmctld.out", "slurmd.out"):
        with contextlib.suppress(OSError):
            lines += [f"{name}: {ln}" for ln in (root / name).read_text().splitlines()[-3:]]
    return " | ".join(lines)


def _down(root: Path) -> None:
    """Stop the daemons whose pids ``up`` wrote to ``<root>/pids``."""
    pids = root / "pids"
    if not pids.exists():
        return
    for pid in reversed([int(x) for x in pids.read_text().split()]):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGTERM)
    pids.unlink()


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in ("up", "down"):
        sys.exit("usage: python tests/slurm_cluster.py up|down <dir>")
    where = Path(sys.argv[2])
    if sys.argv[1] == "down":
        _down(where)
    else:
        c = start(where)
        c.procs.clear()  # leave the daemons running after this script exits
        print(f"export SLURM_CONF={c.conf}")
