"""Any concurrent.futures executor runs a study; a Dask cluster gives the same ledger."""

from __future__ import annotations

import pandas as pd
import pytest
from conftest import small_scenario

from analysis.digest import DIGEST_COLUMNS
from analysis.load import frame_from_columns, read_ledger
from mission.study import run_study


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
