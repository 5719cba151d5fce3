"""Shared fixtures."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def client():
    """A Dask client on a local cluster of 2 worker processes (loopback), one per
    test module."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        # None would still serve HTTP on the default port 8787 (a UserWarning,
        # an error under pytest, when another cluster holds it): a free port
        dashboard_address=":0",
        host="127.0.0.1",
        silence_logs=40,
    )
    with Client(cluster) as c:
        yield c
    cluster.close()
