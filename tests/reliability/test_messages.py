"""Messages a user reads: no markup eaten, no unfilled template, the right file type named, a warning when sync
has to assume the GPS antenna at base_link."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import pytest


def test_zero_quaternion_message_keeps_its_brackets(tmp_path: Path) -> None:
    from costmap_data.cli.common import console, fail
    from costmap_data.geometry.rig import RigError, load_extrinsics

    ext = tmp_path / "ext.yaml"
    ext.write_text("T_base_camera: {translation: [0, 0, 0], rotation_quaternion: [0, 0, 0, 0]}\n"
                   "T_base_imu: {translation: [0, 0, 0]}\nT_base_gps: {translation: [0, 0, 0]}\n")
    with pytest.raises(RigError) as err:
        load_extrinsics(ext)
    with console.capture() as captured:
        fail(err.value)
    text = " ".join(captured.get().split())
    assert "rotation_quaternion [0.0, 0.0, 0.0, 0.0] has zero length: give a unit quaternion [x, y, z, w]" in text


def test_set_problems_name_the_files_not_the_template(tmp_path: Path) -> None:
    from costmap_data.shards.layout import FRAMES, pattern_glob

    assert pattern_glob(FRAMES) == "frames-*.h5"


def test_garbage_bag_is_not_called_an_mcap(tmp_path: Path) -> None:
    from costmap_data.bags.config import ExtractConfig
    from costmap_data.bags.extract import extract

    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "junk.bag").write_bytes(b"#NOTABAG\n" + bytes(range(256)) * 8)
    result = extract([tmp_path / "in"], tmp_path / "out", ExtractConfig(), workers=1)
    error = result.failed["junk"]
    assert "not a ROS1 bag" in error and "MCAP" not in error


def test_undecodable_text_in_a_sqlite_log_is_explained_not_dumped(tmp_path: Path) -> None:
    from costmap_data.bags.discover import BagKind, BagSource
    from costmap_data.bags.handle import explain

    folder = tmp_path / "rec"
    folder.mkdir()
    (folder / "rec_0.db3").write_bytes(b"")
    source = BagSource("rec", BagKind.rosbag2, folder, (folder,))
    err = explain(source, UnicodeDecodeError("utf-8", b"\xff\xfe" * 200, 0, 1, "invalid start byte"))
    text = str(err)
    assert "SQLite storage file is damaged" in text and "does not parse" in text
    assert "copy it again" in text and str(folder) in text
    assert len(text) < 400  # the raw bytes of the record are not dumped


def test_sync_without_extrinsics_warns(tiny_logs: dict[str, Path], clean: object, tmp_path: Path,
                                       caplog: pytest.LogCaptureFixture) -> None:
    from costmap_data.bags.config import ExtractConfig
    from costmap_data.bags.extract import extract
    from costmap_data.sync.config import SyncConfig
    from costmap_data.sync.sync import sync

    survey = tiny_logs["ros2"].parents[1] / "survey" / "track.geojson"
    data = tmp_path / "DATA"
    extract([tiny_logs["ros1"]], data, ExtractConfig(), workers=1)
    with caplog.at_level(logging.WARNING):
        sync(data, SyncConfig(survey=survey, workers=1))
    assert "no --extrinsics, so the GPS antenna is assumed at base_link" in caplog.text
    assert "frame 'gps': log" in caplog.text
    shutil.rmtree(data)


def test_damaged_compressed_block_prints_nothing_raw(tiny_logs: dict[str, Path], tmp_path: Path,
                                                     capfd: pytest.CaptureFixture[str]) -> None:
    """hdf5plugin's LZ4 filter prints "decompressed size not the same" on a damaged block: not to our stdout."""
    import h5py
    import numpy as np

    from costmap_data.bags.config import ExtractConfig
    from costmap_data.bags.extract import extract
    from costmap_data.shards.validate import validate_path

    run = extract([tiny_logs["ros1"]], tmp_path / "DATA", ExtractConfig(), workers=1).runs[0]
    shard = next(Path(run.out_dir).glob("frames-*.h5"))
    with h5py.File(shard) as h5:
        info = h5["stamp_ns"].id.get_chunk_info(0)
    data = bytearray(shard.read_bytes())
    data[info.byte_offset + 4:info.byte_offset + info.size] = np.random.default_rng(0).integers(
        0, 256, info.size - 4, np.uint8).tobytes()
    shard.write_bytes(bytes(data))
    capfd.readouterr()
    problems = validate_path(shard)[str(shard)]
    out = capfd.readouterr()
    assert problems and any("stamp_ns: unreadable" in p for p in problems)
    assert "decompressed size" not in out.out + out.err


def test_a_bad_flag_value_is_blamed_on_the_flag_not_the_config_file(tmp_path: Path) -> None:
    from costmap_data.config import build_config
    from costmap_data.errors import ConfigError
    from costmap_data.train.config import TrainConfig

    good = tmp_path / "good.yaml"
    good.write_text("lr: 0.001\n")
    with pytest.raises(ConfigError) as err:
        build_config(TrainConfig, good, iterations=0)
    assert str(err.value) == "invalid TrainConfig: --iterations: Input should be greater than or equal to 1"
    bad = tmp_path / "bad.yaml"
    bad.write_text("iterations: 0\n")
    with pytest.raises(ConfigError) as err:
        build_config(TrainConfig, bad)
    assert str(err.value).startswith(f"{bad}: invalid TrainConfig: iterations: Input should be")
