"""Session fixtures shared across packages: a tiny labelled data set and two tiny trained runs.

Built once per test session with the project's own stages (label, train) on frames written by the shard writers,
so the evaluation and closed-loop tests do not each pay for labelling and training.
"""

from pathlib import Path

import pytest

TINY_CAMERA = (320, 256)


@pytest.fixture(scope="session")
def tiny_labelled(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """DATA folder: 3 runs x 8 frames along the built-in track, labelled at the default 640x512 input size."""
    from costmap_data.geometry.camera import save_camera_info_yaml
    from costmap_data.geometry.rig import default_rig, save_extrinsics
    from costmap_data.label.config import LabelConfig
    from costmap_data.label.label import LabelInputs, label
    from tests.label.fixtures import write_run
    from tests.label.test_label_stage import centreline_poses

    root = tmp_path_factory.mktemp("tiny")
    rig = default_rig()
    cam = rig.camera.scaled(*TINY_CAMERA)
    save_camera_info_yaml(cam, root / "camera.yaml")
    save_extrinsics(rig, root / "extrinsics.yaml")
    data = root / "DATA"
    for k in range(3):
        write_run(data, f"run-{k}", centreline_poses(8, offset=250 * k), cam)
    label(LabelInputs(data, None, root / "camera.yaml", root / "extrinsics.yaml"),
          LabelConfig(workers=1, norm_max_frames=20))
    return data


@pytest.fixture(scope="session")
def tiny_runs(tiny_labelled: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """``{"topdown": RUN, "imageplane": RUN}``: the tiny preset trained for 6 steps on :func:`tiny_labelled`."""
    from costmap_data.train.config import TrainConfig
    from costmap_data.train.loop import train

    out = {}
    for target in ("topdown", "imageplane"):
        run = tmp_path_factory.mktemp(f"run-{target}")
        train(tiny_labelled, run, TrainConfig(target=target, preset="tiny", iterations=6, batch_size=4, workers=0,
                                              warmup=0, val_every=3, tensorboard=False))
        out[target] = run
    return out


@pytest.fixture()
def one_torch_thread():
    """Tiny tensors: one intra-op torch thread (OpenMP workers stall on a shared 2-core machine); restored after."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
