"""Stages on a Ray cluster of two nodes started on this machine: the same shards as the local executor, also when
a worker process dies in the middle of a task (Ray retries it)."""

import json
import os
import shutil
import sys
from pathlib import Path

import pytest

from costmap_data.executor import LocalExecutor, make_executor
from costmap_data.label.config import LabelConfig
from costmap_data.label.label import LabelInputs, label
from tests.bags.bagfixtures import make_log
from tests.executor.contents import shard_contents
from tests.label.fixtures import write_run
from tests.label.test_label_stage import centreline_poses, rig_files

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster():
    """A head and a second node (one CPU each) on localhost, stopped after the module's tests."""
    from ray.cluster_utils import Cluster

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import this test module
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    c.add_node(num_cpus=1)
    c.wait_for_nodes()
    yield c.address
    if ray.is_initialized():
        ray.shutdown()
    c.shutdown()


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("rayworld")
    cam, cam_yaml, ext_yaml = rig_files(root)
    data = root / "DATA"
    for k in range(2):
        write_run(data, f"run-{k}", centreline_poses(7, offset=300 * k), cam, usable=[i != 3 for i in range(7)])
    return data, cam_yaml, ext_yaml


def _label(world, dst: Path, executor) -> dict:
    data, cam, ext = world
    shutil.copytree(data, dst)
    cfg = LabelConfig(input_size=(160, 128), output_size=(80, 64), norm_max_frames=50, chunk_frames=2, workers=1)
    label(LabelInputs(dst, None, cam, ext), cfg, executor=executor)
    contents = shard_contents(dst / "labeled")
    for entry in contents.values():  # the inputs' paths name the copy
        entry["attrs"]["inputs"] = [(r["blake3"], r["size"]) for r in json.loads(entry["attrs"]["inputs"])]
    manifest = json.loads((dst / "manifest.json").read_text())
    return {"shards": contents, "normalization": manifest["normalization"], "splits": manifest["splits"]}


class DieOnce:
    """Wraps a task function: the first call anywhere kills its worker process (no clean-up, like a lost node)."""

    def __init__(self, fn, marker: Path) -> None:
        self.fn, self.marker = fn, marker

    def __call__(self, item):
        try:
            fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return self.fn(item)
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        os._exit(1)


def test_label_on_ray_equals_local_and_survives_a_killed_worker(cluster, world, tmp_path: Path) -> None:
    local = _label(world, tmp_path / "local", LocalExecutor(1))
    assert len(local["shards"]) == 6  # 2 runs x 3 chunks of 2 frames

    executor = make_executor("ray", address=cluster)
    try:
        assert executor.workers == 2
        on_ray = _label(world, tmp_path / "ray", executor)
        assert on_ray == local

        marker = tmp_path / "died"
        inner = executor.run
        executor.run = lambda fn, items: inner(DieOnce(fn, marker), items)  # type: ignore[method-assign]
        retried = _label(world, tmp_path / "killed", executor)
    finally:
        executor.close()
    assert marker.is_file()  # a worker process really died mid-task
    assert retried == local


def test_extract_on_ray_equals_local(cluster, tmp_path: Path) -> None:
    from costmap_data.bags.config import ExtractConfig
    from costmap_data.bags.extract import extract

    make_log(tmp_path / "bags", "ros1", name="a")
    make_log(tmp_path / "bags", "ros1", name="b", n_frames=4)
    local = extract([tmp_path / "bags"], tmp_path / "local", ExtractConfig(), workers=1)
    executor = make_executor("ray", address=cluster)
    try:
        on_ray = extract([tmp_path / "bags"], tmp_path / "ray", ExtractConfig(), executor=executor)
    finally:
        executor.close()
    assert [r.status for r in on_ray.runs] == [r.status for r in local.runs] == ["done", "done"]
    assert [r.frames for r in on_ray.runs] == [r.frames for r in local.runs]
    want, got = shard_contents(tmp_path / "local"), shard_contents(tmp_path / "ray")
    assert sorted(want) == sorted(got) and len(want) == 4  # frames + series of each run
    for rel in want:
        assert want[rel]["datasets"] == got[rel]["datasets"], rel


def test_sync_on_ray_equals_local(cluster, tmp_path: Path) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "sync"))
    from sync_rawrun import write_raw_run, write_survey

    from costmap_data.sync.config import SyncConfig
    from costmap_data.sync.sync import sync

    for name in ("a", "b"):
        write_raw_run(tmp_path / "local" / "raw" / name, seconds=3.0)
    shutil.copytree(tmp_path / "local", tmp_path / "ray")
    cfg = SyncConfig(survey=write_survey(tmp_path / "t.geojson"))
    sync(tmp_path / "local", cfg)
    executor = make_executor("ray", address=cluster)
    try:
        result = sync(tmp_path / "ray", cfg, executor=executor)
    finally:
        executor.close()
    assert [r.status for r in result.runs] == ["done", "done"]
    want, got = shard_contents(tmp_path / "local" / "synced"), shard_contents(tmp_path / "ray" / "synced")
    assert sorted(want) == sorted(got) == ["a/poses.h5", "b/poses.h5"]
    for rel in want:
        assert want[rel]["datasets"] == got[rel]["datasets"], rel
