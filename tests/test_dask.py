"""Any concurrent.futures executor runs a study; a Dask cluster gives the same ledger."""

from __future__ import annotations

import logging
import os
import signal
import threading
import time

import pandas as pd
import pytest
from conftest import small_scenario

from analysis.digest import DIGEST_COLUMNS
from ledger.read import frame_from_columns, read_ledger
from mission.study import run_study


@pytest.mark.slow
def test_sequential_process_pool_and_dask_cluster_write_identical_ledgers(tmp_path):
    distributed = pytest.importorskip("distributed")
    scenario = small_scenario(
        runs=5,
        policies=[{"name": "random"}, {"name": "informed_static"}, {"name": "linucb_hybrid"}],
    )
    run_study(scenario, tmp_path / "seq", jobs=1)
    run_study(scenario, tmp_path / "pool", jobs=2)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        report = run_study(
            scenario, tmp_path / "dask", executor=client.get_executor(), keep=DIGEST_COLUMNS
        )
    assert report.ok and report.runs_done == 5
    sequential = (tmp_path / "seq" / "ledger.csv").read_bytes()
    assert (tmp_path / "pool" / "ledger.csv").read_bytes() == sequential
    assert (tmp_path / "dask" / "ledger.csv").read_bytes() == sequential
    # the analysis columns come back from remote workers too, equal to the ledger's
    pd.testing.assert_frame_equal(
        frame_from_columns(report.take_kept()),
        read_ledger(tmp_path / "seq", DIGEST_COLUMNS),
        check_exact=True,
    )


@pytest.mark.slow
def test_a_study_whose_dask_workers_all_die_stops_after_a_bounded_wait(
    tmp_path, capsys, monkeypatch
):
    distributed = pytest.importorskip("distributed")
    import yaml

    from mission import study
    from mission.cli import main
    from mission.config import load_scenario
    from mission.study import supervisor

    monkeypatch.setattr(supervisor, "DASK_WORKER_WAIT", 2.0)
    path = tmp_path / "s.yaml"
    data = {
        "name": "dask_dies",
        "clock": {"duration_days": 4.0},  # 80 runs: a few seconds on one worker
        "actors": {"crew": 2, "ground": 2},
        "policies": ["random", "informed_static"],
        "runs": 80,
        "seed": 4,
    }
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        pids = list(client.run(os.getpid).values())

        def kill_every_worker() -> None:
            for nanny in cluster.workers.values():
                nanny.close_gracefully()  # a nanny would restart it: this death is for good
            for pid in pids:
                os.kill(pid, signal.SIGKILL)

        def hung(signum, frame):
            raise TimeoutError("the study hung after its workers died")

        # a hang must fail this test, not the suite: the alarm interrupts it
        previous = signal.signal(signal.SIGALRM, hung)
        timer = threading.Timer(1.0, kill_every_worker)
        timer.start()
        started = time.monotonic()
        signal.alarm(60)
        try:
            code = main([str(path), "--out", str(out), "--scheduler", cluster.scheduler_address])
        finally:
            signal.alarm(0)
            signal.signal(signal.SIGALRM, previous)
        elapsed = time.monotonic() - started
        timer.join()
    err = capsys.readouterr().err
    assert code == 1, err
    assert elapsed < 2.0 + 20, elapsed  # the bounded wait, not a hang
    assert "every worker of the Dask cluster is gone (none for 2 s); the study stopped" in err
    assert f"continue with: mission-sim --resume --out {out} --scheduler tcp://" in err
    kept = study.finished_runs(load_scenario(path), out)
    assert kept < 80 and f": {kept} of 80 run(s) finished and kept in {out}" in err
    assert not (out / "ledger.csv").exists()
    study.lock_folder(out).release()  # the lock went with the study


@pytest.mark.slow
@pytest.mark.parametrize("address", ["not-an-address", "tcp://127.0.0.1:1"])
def test_a_scheduler_that_cannot_be_reached_is_a_message(tmp_path, capsys, address):
    pytest.importorskip("distributed")
    import dask
    import yaml

    from mission.cli import main

    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump({"name": "nowhere", "actors": {"crew": 1, "ground": 1}}))
    # port 1 refuses at once; the retries until the connect timeout are what take time
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert main([str(path), "--out", str(tmp_path / "out"), "--scheduler", address]) == 2
    err = capsys.readouterr().err
    assert f"--scheduler {address}: cannot connect to a Dask scheduler there (" in err


@pytest.mark.slow
def test_a_study_whose_dask_scheduler_dies_stops_with_a_message(tmp_path, capfd):
    distributed = pytest.importorskip("distributed")
    import dask
    import yaml

    from mission.cli import main

    path = tmp_path / "s.yaml"
    data = {
        "name": "dask_scheduler_dies",
        "clock": {"duration_days": 4.0},
        "actors": {"crew": 2, "ground": 2},
        "policies": ["random", "informed_static"],
        "runs": 80,
        "seed": 4,
    }
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    # silence_logs: the cluster's own worker process logs its lost heartbeat with a
    # traceback on the same stderr when the machine is slow; those lines are the test
    # cluster's, not mission-sim's (whose output is what the asserts below judge)
    cluster = distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.CRITICAL,
    )

    def hung(signum, frame):
        raise TimeoutError("the study hung after its scheduler died")

    previous = signal.signal(signal.SIGALRM, hung)
    timer = threading.Timer(1.0, cluster.close)  # scheduler and workers, all at once
    started = time.monotonic()
    # the client gives up reconnecting after the connect timeout
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        timer.start()
        signal.alarm(90)
        try:
            code = main([str(path), "--out", str(out), "--scheduler", cluster.scheduler_address])
        finally:
            signal.alarm(0)
            signal.signal(signal.SIGALRM, previous)
            timer.join()
    elapsed = time.monotonic() - started
    err = capfd.readouterr().err
    assert code == 1, err
    assert elapsed < 30, elapsed
    assert "the connection to the Dask scheduler is lost" in err
    assert "continue with: mission-sim --resume --out" in err
    assert "Traceback" not in err, err
