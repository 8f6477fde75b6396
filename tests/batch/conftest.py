"""A real local Dask cluster (2 worker processes, one thread each, on 127.0.0.1) and a
small synthetic study: two good trials in two folders, one broken file, a template."""

from __future__ import annotations

import shutil
from pathlib import Path

import distributed
import pytest
from batch_testutil import gappy_trial

import mocapkit.io as mio
from mocapkit.batch import local_cluster
from mocapkit.template import build_template, write_template


@pytest.fixture(scope="session")
def client():
    """A real LocalCluster (2 processes, one thread each, 127.0.0.1) shared by the tests
    that do not kill its workers."""
    with local_cluster(2) as cluster, distributed.Client(cluster) as c:
        yield c


@pytest.fixture(scope="session")
def study_master(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("study")
    (root / "raw" / "s1").mkdir(parents=True)
    mio.write(gappy_trial(300, 1), root / "raw" / "a.c3d")
    mio.write(gappy_trial(400, 2), root / "raw" / "s1" / "b.trc")
    good = (root / "raw" / "a.c3d").read_bytes()
    (root / "raw" / "s1" / "broken.c3d").write_bytes(good[:3000])  # truncated
    write_template(build_template(gappy_trial(300, 0, gaps=False))[0], root / "body.toml")
    return root


@pytest.fixture
def study(study_master, tmp_path) -> Path:
    """A fresh copy of the synthetic study for one test."""
    dst = tmp_path / "study"
    shutil.copytree(study_master, dst)
    return dst
