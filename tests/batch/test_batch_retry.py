"""A worker killed (SIGKILL) in the middle of a trial: Dask runs the task again on another
worker and the trial is done, with the output the single-file commands give."""

from __future__ import annotations

import os
import signal
import threading
import time

import distributed
from batch_testutil import gappy_trial

import mocapkit.io as mio
from mocapkit.batch import local_cluster, run


def _kill_first_worker_running(client, key_prefix: str, killed: list, timeout=60.0):
    """Wait until a task of the batch runs on a worker, let it work a moment, SIGKILL
    that worker's process."""
    pids = client.run(os.getpid)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for address, keys in client.processing().items():
            if any(str(k).startswith(key_prefix) for k in keys):
                time.sleep(0.5)  # inside the task (its first import alone takes longer)
                killed.append(address)
                os.kill(pids[address], signal.SIGKILL)
                return
        time.sleep(0.05)


def test_worker_killed_mid_task_is_retried(study, tmp_path):
    slow = study / "raw" / "slow.c3d"
    mio.write(gappy_trial(3000, 5), slow)
    killed: list = []
    with local_cluster(2) as cluster, distributed.Client(cluster) as client:
        killer = threading.Thread(
            target=_kill_first_worker_running,
            args=(client, "mocapkit-batch-", killed),
            daemon=True,
        )
        killer.start()
        res = run(
            [slow],
            tmp_path / "out",
            label={"template": [str(study / "body.toml")]},
            fill={"method": "spline"},
            client=client,
            progress=False,
        )
        killer.join(timeout=60)
    assert killed, "the task was never seen running"
    (rec,) = res.trials
    assert rec.status == "done", rec.error
    assert rec.worker != killed[0]  # another worker (or the nanny's new one) did it
    out = mio.read(tmp_path / "out" / "slow.c3d")
    assert out.n_frames == 3000 and rec.fill.gaps_filled == 2
