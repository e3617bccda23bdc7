"""`lerobot-dats --executor slurm` on a real single-node SLURM cluster that the tests start (munged, slurmctld,
slurmd, with a config and a munge key of their own: nothing of the machine's is touched)."""

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import free_port, missing_in_ci, run_dats, tree_digest
from .test_rewrite import check_same_dataset, check_values

DAEMONS = ("munged", "slurmctld", "slurmd", "sbatch", "squeue", "scontrol")
SLURM_FLAGS = ["--executor", "slurm", "--slurm-partition", "cpu", "--num-workers", "2", "--slurm-cpus-per-task", "1"]


def slurm_conf(folder: Path, host: str) -> str:
    return f"""ClusterName=triman-test
SlurmctldHost={host}
SlurmctldPort={free_port()}
SlurmdPort={free_port()}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
AuthType=auth/munge
AuthInfo=socket={folder}/munge/socket
CredType=cred/munge
SlurmUser=root
ReturnToService=2
SlurmctldPidFile={folder}/slurmctld.pid
SlurmdPidFile={folder}/slurmd.pid
SlurmdSpoolDir={folder}/slurmd
StateSaveLocation={folder}/state
SlurmctldLogFile={folder}/slurmctld.log
SlurmdLogFile={folder}/slurmd.log
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
NodeName={host} CPUs={os.cpu_count()} RealMemory=8000 State=UNKNOWN
PartitionName=cpu Nodes={host} Default=YES MaxTime=INFINITE State=UP
"""


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A running cluster: SLURM_CONF points at it while the module's tests run; everything started is stopped."""
    missing = [d for d in DAEMONS if shutil.which(d) is None]
    if missing:
        missing_in_ci(f"no {', '.join(missing)} (apt-get install slurm-wlm munge)", "the SLURM test")
    if os.geteuid() != 0:
        missing_in_ci("no root (slurmd launches jobs as root here)", "the SLURM test")
    folder = tmp_path_factory.mktemp("slurm")
    for sub in ("munge", "state", "slurmd"):
        (folder / sub).mkdir()
    key = folder / "munge/munge.key"
    key.write_bytes(os.urandom(1024))
    key.chmod(0o400)
    munge = folder / "munge"
    files = {"socket": "socket", "key-file": "munge.key", "pid-file": "pid", "log-file": "log", "seed-file": "seed"}
    subprocess.run(["munged", "--force", *(f"--{k}={munge / v}" for k, v in files.items())], check=True)
    conf = folder / "slurm.conf"
    conf.write_text(slurm_conf(folder, socket.gethostname().split(".")[0]))
    env = {**os.environ, "SLURM_CONF": str(conf)}
    daemons = [
        subprocess.Popen([name, "-D", *extra], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for name, extra in (("slurmctld", ["-c"]), ("slurmd", []))
    ]
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SLURM_CONF", str(conf))
        try:
            wait_for(lambda: sinfo_state() == "idle", 60, "the node to come up idle")
            yield folder
        finally:
            subprocess.run(["scancel", "--user=root"], capture_output=True)
            for daemon in daemons:
                daemon.terminate()
                daemon.wait(timeout=30)
            subprocess.run(["kill", (munge / "pid").read_text().strip()], check=False)


def sinfo_state() -> str:
    return subprocess.run(["sinfo", "-h", "-o", "%T"], capture_output=True, text=True).stdout.strip()


def wait_for(done, seconds: float, what: str) -> None:
    deadline = time.monotonic() + seconds
    while not done():
        assert time.monotonic() < deadline, f"timed out after {seconds} s waiting for {what}"
        time.sleep(0.5)


def queue() -> list[str]:
    return subprocess.run(["squeue", "-h", "-o", "%i"], capture_output=True, text=True).stdout.split()


def job(job_id: str) -> str:
    return subprocess.run(["scontrol", "show", "job", "-o", job_id], capture_output=True, text=True).stdout


def submitted(out: str) -> tuple[str, str]:
    """(array job, merge job) from the command's summary line."""
    line = next(t for t in out.splitlines() if t.startswith("Submitted:"))
    words = line.replace(";", "").split()
    return words[words.index("job") + 1], words[words.index("merge") + 2]


def test_slurm_writes_the_local_executors_dataset_and_a_failed_task_is_resumed(
    cluster, source, dats_output, tmp_path, capsys
):
    """The shard array and a merge job that waits for it (afterok); a task that fails cancels the merge and leaves
    nothing at the destination; the same command then resubmits only that task, and the merged dataset is the
    one the local executor writes."""
    before = tree_digest(source)
    subprocess.run(["scontrol", "update", "PartitionName=cpu", "State=DOWN"], check=True)  # jobs wait
    out = tmp_path / "sharded"
    assert run_dats(source, out, *SLURM_FLAGS) == 0
    array, merge = submitted(capsys.readouterr().out)
    assert "ArrayTaskId=0-1" in job(array) and f"Dependency=afterok:{array}_*" in job(merge)
    (staging,) = tmp_path.glob(".sharded.partial-*")
    # Task 1 cannot write its records (a folder is where its file goes), after writing its shard.
    blocker = staging / "records/00001.tmp"
    blocker.mkdir(parents=True)
    assert run_dats(source, out, *SLURM_FLAGS) == 2  # jobs of this run are queued: no second submission
    assert f"SLURM jobs {array}, {merge} of this run are still queued" in capsys.readouterr().err
    subprocess.run(["scontrol", "update", "PartitionName=cpu", "State=UP"], check=True)
    wait_for(lambda: not queue(), 300, "the jobs to end")
    assert not out.exists()
    logs = "".join(p.read_text() for p in (staging / "logs/write/slurm_logs").glob(f"{array}_*.out"))
    assert "IsADirectoryError" in logs and (staging / "records/00000.json").exists()

    blocker.rmdir()
    assert run_dats(source, out, *SLURM_FLAGS) == 0
    captured = capsys.readouterr()
    assert "resuming" in captured.err and "writes 1 shard(s)" in captured.out
    assert json.loads((staging / "logs/write/ranks_to_run.json").read_text()) == [1]
    wait_for(lambda: not queue(), 300, "the rerun's jobs to end")
    check_values(out, "dats")
    check_same_dataset(dats_output, out)
    assert tree_digest(source) == before


def test_slurm_refuses_to_push_to_the_hub(source, tmp_path, capsys):
    """The merge runs after the command has returned: there is nothing to push yet, so nothing is submitted."""
    out = tmp_path / "never"
    assert run_dats(source, out, *SLURM_FLAGS, "--push-to-hub") == 2
    assert "--push-to-hub cannot follow a SLURM run" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".never.partial-*"))


def test_a_job_finds_this_python_or_says_why_not(tmp_path, monkeypatch):
    """The job script's environment line puts this environment's scripts first on PATH; where a compute node
    cannot see them (no shared file system), the job ends at once with the reason."""
    from lerobot_triman.processors.dats import executor

    here = subprocess.run(
        ["bash", "-c", f"{executor.job_environment()}; command -v launch_pickled_pipeline"],
        capture_output=True,
        text=True,
    )
    assert here.returncode == 0 and Path(here.stdout.strip()).parent == Path(sys.executable).parent
    elsewhere = tmp_path / "not shared" / "bin"  # a space: the path is quoted
    monkeypatch.setattr(executor.sysconfig, "get_path", lambda name: str(elsewhere))
    there = subprocess.run(["bash", "-c", executor.job_environment()], capture_output=True, text=True)
    assert there.returncode == 2
    assert f"{elsewhere} (the Python environment that submitted this job) is not on" in there.stderr
    assert "it must be on a file system the compute nodes share" in there.stderr
