"""Benchmark of the exported networks: batch-1 cost maps per second on this CPU for torch (``Predictor.predict``),
TorchScript (``torch.jit.load`` of ``costmap-data export --format torchscript``) and onnxruntime (``--format onnx``).

    .venv/bin/python scripts/bench_export.py [RUN] [--preset demo] [--threads 1] [--frames 40]

Without RUN, a freshly initialised network of ``--preset`` (top-down target) is timed: the speed does not depend on
the weights. Every runtime gets the same uint8 BGR frames at the network's input size, one at a time, and the
figures are frames per CPU second of this process (``time.process_time``; with one thread this is robust to other
jobs on a shared machine) beside frames per wall second. Prints ``uptime`` first.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np


def _make_run(root: Path, preset: str) -> Path:
    import torch

    from costmap_data.train.checkpoint import save_checkpoint
    from costmap_data.train.models import build_model, net_config

    torch.manual_seed(0)
    cfg = net_config(preset, "topdown")
    model = build_model(cfg)
    run = root / "run"
    (run / "checkpoints").mkdir(parents=True)
    save_checkpoint(run / "checkpoints" / "best.pt", {
        "model_config": cfg.model_dump(mode="json"), "model": model.state_dict(),
        "normalization": {"mean": [100.0, 110.0, 120.0], "std": [50.0, 55.0, 60.0]},
        "config": {"target": "topdown", "preset": preset}})
    return run


def _time(fn: Callable[[np.ndarray], object], frames: np.ndarray) -> tuple[float, float]:
    fn(frames[:1])  # warm-up (allocations, graph optimisation)
    fn(frames[1:2])
    cpu, wall = time.process_time(), time.perf_counter()
    for i in range(len(frames)):
        fn(frames[i : i + 1])
    return len(frames) / (time.process_time() - cpu), len(frames) / (time.perf_counter() - wall)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", nargs="?", type=Path, help="a training run (default: a fresh --preset network)")
    parser.add_argument("--preset", default="demo", help="preset of the fresh network when no RUN is given")
    parser.add_argument("--threads", type=int, default=1, help="intra-op threads of every runtime")
    parser.add_argument("--frames", type=int, default=40, help="frames timed per runtime")
    args = parser.parse_args(argv)

    import onnxruntime as ort
    import torch

    from costmap_data.export import export_run
    from costmap_data.inference import Predictor

    torch.set_num_threads(args.threads)
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())
    with tempfile.TemporaryDirectory() as tmp:
        run = args.run or _make_run(Path(tmp), args.preset)
        predictor = Predictor.load(run, device="cpu")
        w, h = predictor.input_size
        frames = np.random.default_rng(0).integers(0, 256, size=(args.frames, h, w, 3), dtype=np.uint8)
        onnx = export_run(run, "onnx", Path(tmp) / "net.onnx").path
        ts = export_run(run, "torchscript", Path(tmp) / "net.pt").path
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = args.threads
        opts.inter_op_num_threads = 1
        session = ort.InferenceSession(str(onnx), opts, providers=["CPUExecutionProvider"])
        scripted = torch.jit.load(str(ts))

        def run_ts(x: np.ndarray) -> object:
            with torch.no_grad():
                return scripted(torch.from_numpy(x))

        runtimes: dict[str, Callable[[np.ndarray], object]] = {
            "torch (Predictor.predict)": predictor.predict,
            "TorchScript": run_ts,
            "onnxruntime": lambda x: session.run(["cost"], {"image": x}),
        }
        print(f"{predictor.preset} {predictor.target} network, input {w}x{h}, batch 1, {args.threads} thread(s), "
              f"{args.frames} frames")
        print(f"{'runtime':28s} {'Hz/CPU-s':>9s} {'Hz wall':>8s}")
        for name, fn in runtimes.items():
            cpu_hz, wall_hz = _time(fn, frames)
            print(f"{name:28s} {cpu_hz:9.1f} {wall_hz:8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
