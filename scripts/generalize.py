"""``make generalize``'s held-out half and its report: networks trained on randomised worlds, scored on tracks
that no training world used, and driven there.

    python scripts/generalize.py heldout --out GENERALIZE_OUT --survey S1 [--survey S2 ...] [options]
    python scripts/generalize.py report --out GENERALIZE_OUT

``heldout``: for every survey S (named after its folder, e.g. ``marietta``, or its file stem), synthesise runs on
S with the harder camera (``scripts/generalize/heldout-world.yaml``) into ``OUT/heldout/<name>/world``, extract,
sync and label them into ``OUT/heldout/<name>/data`` (half of the runs in the test split: the baselines are
fitted on the other half, so the constant baseline knows the held-out track's own statistics), evaluate both
networks of ``OUT/runs/{topdown,imageplane}`` there (``OUT/heldout/<name>/eval/<target>``) and drive the top-down
network on S (``OUT/heldout/<name>/drive``). Every command is the ordinary CLI, printed before it runs; each
stage skips what is already done. Wall time per step goes to ``OUT/heldout/<name>/times.json``.

``report``: ``OUT/report.md`` and ``OUT/report.json``: per held-out survey the score, baseline, skill and 95 %
intervals of both networks (own frame and on the shared top-down map) and the laps, next to the same figures on
the randomised worlds' own test split ("same track distribution", kept apart from "unseen track").
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
CLI = str(Path(sys.executable).parent / "costmap-data")


def survey_name(path: Path) -> str:
    """``marietta`` for ``.../marietta/track_boundaries.npz``; the stem for a file of its own name."""
    p = Path(path)
    generic = {"track_boundaries", "track", "costmap", "track_data", "survey"}
    return p.parent.name if p.stem in generic and p.parent.name else p.stem


def run(cmd: list[str], times: dict[str, float], key: str) -> None:
    print("+", " ".join(shlex.quote(c) for c in cmd), flush=True)
    t0 = time.monotonic()
    subprocess.run(cmd, check=True)
    times[key] = times.get(key, 0.0) + time.monotonic() - t0


def heldout(args: argparse.Namespace) -> None:
    out = Path(args.out)
    runs = out / "runs"
    missing = [s for s in args.survey if not Path(s).exists()]
    if missing:
        raise SystemExit(f"ERROR: held-out survey not found: {', '.join(map(str, missing))}")
    drives = _Drives()
    try:
        _heldout_surveys(args, out, runs, drives)
    finally:
        drives.wait()  # a drive still running finishes (and is reported) before any error leaves


def _heldout_surveys(args: argparse.Namespace, out: Path, runs: Path, drives: _Drives) -> None:
    for i, survey in enumerate(args.survey):
        survey = Path(survey)
        name = survey_name(survey)
        base = out / "heldout" / name
        world, data = base / "world", base / "data"
        times: dict[str, float] = {}
        run([CLI, "synth", "--out", str(world), "--config", str(HERE / "generalize" / "heldout-world.yaml"), "--track",
             str(survey), "--runs", str(args.runs), "--duration", str(args.seconds), "--camera-hz", str(args.hz),
             "--image-size", "640x512", "--format", "ros1", "--seed", str(args.seed + 1000 + i), "--workers",
             str(args.workers)], times, "synth")
        run([CLI, "extract", str(world / "bags"), "--out", str(data)], times, "extract")
        run([CLI, "sync", str(data), "--survey", str(world / "survey"), "--extrinsics",
             str(world / "rig" / "extrinsics.yaml")], times, "sync")
        run([CLI, "label", str(data), "--homography", "--survey", str(world / "survey"), "--camera",
             str(world / "rig" / "camera.yaml"), "--extrinsics", str(world / "rig" / "extrinsics.yaml"),
             "--truth", str(world / "truth"), "--test-fraction", "0.5", "--val-fraction", "0"], times, "label")
        for target in ("topdown", "imageplane"):
            if (runs / target).is_dir():
                run([CLI, "evaluate", str(runs / target), "--data", str(data), "--out",
                     str(base / "eval" / target), "--config", str(HERE / "generalize" / "evaluate.yaml")],
                    times, f"evaluate_{target}")
        if args.laps > 0 and (runs / "topdown").is_dir():
            drives.start([CLI, "drive", str(runs / "topdown"), "--costmap", "model", "--track", str(survey),
                          "--speed", str(args.speed), "--laps", str(args.laps), *shlex.split(args.drive_args),
                          "--out", str(base / "drive" / "topdown")], times, base, survey)
        else:
            _write_times(base, survey, times)


def _write_times(base: Path, survey: Path, times: dict[str, float]) -> None:
    (base / "times.json").write_text(json.dumps({"survey": str(survey), **times}, indent=1) + "\n")


class _Drives:
    """The closed-loop drives, each in its own process (one torch thread) beside the next survey's data work: a
    drive is one core's work for minutes, so on two cores it overlaps the next survey's synth and evaluation."""

    def __init__(self) -> None:
        self.running: list[tuple[subprocess.Popen[bytes], float, dict[str, float], Path, Path]] = []

    def start(self, cmd: list[str], times: dict[str, float], base: Path, survey: Path) -> None:
        print("+ (background)", " ".join(shlex.quote(c) for c in cmd), flush=True)
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        self.running.append((subprocess.Popen(cmd, env=env), time.monotonic(), times, base, survey))

    def wait(self) -> None:
        failed = []
        for proc, t0, times, base, survey in self.running:
            rc = proc.wait()
            times["drive"] = time.monotonic() - t0
            _write_times(base, survey, times)
            if rc:
                failed.append(f"{survey_name(survey)} (exit {rc})")
        if failed:
            raise SystemExit(f"ERROR: drive failed on {', '.join(failed)}")


# ----------------------------------------------------------------------------------------------- the report
def _evidence(scores: Path) -> dict[str, Any] | None:
    if not scores.is_file():
        return None
    doc = json.loads(scores.read_text(encoding="utf-8"))
    return doc.get("evidence") or {"legacy": doc}


def _figures(ev: dict[str, Any] | None, family: str) -> dict[str, Any] | None:
    """score / interval / baseline / skill of a family (``own_frame`` or ``topdown_frame``)."""
    if ev is None:
        return None
    if "legacy" in ev:  # before the evaluation metrics landed: the score only
        s = ev["legacy"].get("score") or ev["legacy"].get("overall", {}).get("score")
        return {"score": s}
    fam = ev.get(family, {})
    summary = fam.get("overall") if family == "own_frame" else fam.get("all_track")
    return summary


def _fmt(x: Any, digits: int = 3) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _ival(iv: Any) -> str:
    if not iv or iv[0] is None:
        return ""
    return f" [{iv[0]:.3f}, {iv[1]:.3f}]"


def _row(where: str, target: str, family: str, f: dict[str, Any] | None) -> str:
    if f is None:
        return f"| {where} | {target} | {family} | – | – | – | – | – | – |"
    base = f.get("baseline")
    base_v = f.get(base) if base else None
    return (f"| {where} | {target} | {family} | {_fmt(f.get('score'))}{_ival(f.get('interval'))} | "
            f"{_fmt(base_v)} ({base or '–'}) | {_fmt(f.get('skill'))}{_ival(f.get('skill_interval'))} | "
            f"{_fmt(f.get('ceiling'))} | {_fmt(f.get('share_of_ceiling'))}{_ival(f.get('share_of_ceiling_interval'))} "
            f"| {f.get('frames', '–')} |")


def paper_finding(td: dict[str, Any] | None, ip: dict[str, Any] | None) -> str:
    """The paper's finding on the same top-down map: is the image-plane network's skill below the top-down one's
    beyond what their ceilings allow? Compared as share of ceiling (skill / the ceiling's skill), with intervals."""
    keys = ("share_of_ceiling", "share_of_ceiling_interval")
    if not td or not ip or any(td.get(k) is None or ip.get(k) is None for k in keys):
        return "not judged: a network's same-map figures (share of ceiling with its interval) are missing"
    (tl, th), (il, ih) = td["share_of_ceiling_interval"], ip["share_of_ceiling_interval"]
    figs = (f"top-down {td['share_of_ceiling']:.3f} [{tl:.3f}, {th:.3f}] vs image-plane "
            f"{ip['share_of_ceiling']:.3f} [{il:.3f}, {ih:.3f}] of their ceilings' skill (ceilings {td['ceiling']:.3f} "
            f"and {ip['ceiling']:.3f})")
    if tl > ih:
        return f"**holds**: {figs}; the intervals do not overlap"
    if il > th:
        return f"**does not hold (reversed)**: {figs}; the image-plane network is ahead, the intervals do not overlap"
    return f"**not shown**: {figs}; the intervals overlap, so this run cannot tell them apart"


def label_error(world: Path) -> dict[str, float] | None:
    """Mean over the frames of the truth's per-frame label error (harder worlds), or None without it."""
    import numpy as np

    from costmap_data.sim.truth import read_truth

    med, p90, px = [], [], []
    for path in sorted((world / "truth").glob("*.h5")):
        cam = read_truth(path).camera
        if "label_error_m" in cam:
            med.append(cam["label_error_m"][:, 0])
            p90.append(cam["label_error_m"][:, 1])
            px.append(cam["label_error_px"][:, 0])
    if not med:
        return None
    return {"median_m": float(np.nanmean(np.concatenate(med))), "p90_m": float(np.nanmean(np.concatenate(p90))),
            "median_px": float(np.nanmean(np.concatenate(px)))}


def report(args: argparse.Namespace) -> None:
    out = Path(args.out)
    rows: list[str] = []
    doc: dict[str, Any] = {"same_track_distribution": {}, "unseen_tracks": {}}
    for target in ("topdown", "imageplane"):
        ev = _evidence(out / "runs" / target / "eval" / "scores.json")
        for family in ("own_frame", "topdown_frame"):
            f = _figures(ev, family)
            doc["same_track_distribution"].setdefault(target, {})[family] = f
            rows.append(_row("randomised test worlds (same distribution)", target, family, f))
    drives: list[str] = []
    errors: list[str] = []
    train_err = label_error(out / "world")
    if train_err is not None:
        errors.append(f"| training worlds | {train_err['median_m']:.3f} | {train_err['p90_m']:.3f} | "
                      f"{train_err['median_px']:.2f} |")
    for base in sorted((out / "heldout").glob("*")) if (out / "heldout").is_dir() else []:
        name = base.name
        entry: dict[str, Any] = {}
        for target in ("topdown", "imageplane"):
            ev = _evidence(base / "eval" / target / "scores.json")
            for family in ("own_frame", "topdown_frame"):
                f = _figures(ev, family)
                entry.setdefault(target, {})[family] = f
                rows.append(_row(f"unseen: {name}", target, family, f))
        summ = base / "drive" / "topdown" / "summary.json"
        if summ.is_file():
            s = json.loads(summ.read_text(encoding="utf-8"))
            entry["drive"] = {k: s.get(k) for k in ("target_speed", "laps_attempted", "laps_completed", "failures",
                                                    "failure_reasons", "avg_lap_s", "wall_s")}
            drives.append(f"| {name} | {s.get('target_speed')} | {s.get('laps_completed')} / "
                          f"{s.get('laps_attempted')} | {s.get('failures')} {s.get('failure_reasons') or ''} | "
                          f"{_fmt(s.get('avg_lap_s'), 2)} | {_fmt(s.get('wall_s'), 0)} |")
        err = label_error(base / "world")
        if err is not None:
            entry["label_error"] = err
            errors.append(f"| {name} | {err['median_m']:.3f} | {err['p90_m']:.3f} | {err['median_px']:.2f} |")
        times = base / "times.json"
        if times.is_file():
            entry["times_s"] = json.loads(times.read_text(encoding="utf-8"))
        doc["unseen_tracks"][name] = entry
    lines = [
        "# make generalize: networks trained on randomised worlds, scored on tracks they never saw", "",
        "Score = 1 − mean |prediction − truth| over scored track pixels; baseline = the stronger of the constant and",
        "per-pixel predictions fitted on the train split of the same data (on a held-out survey: on its other",
        "half of runs); skill = (score − baseline) / (1 − baseline); [95 % block-bootstrap intervals].",
        "'same distribution' rows are randomised worlds of the training distribution (their test split), NOT",
        "unseen tracks; 'unseen' rows are runs on surveys that no training world used.", "",
        "| where | network | scored on | score [95 %] | baseline | skill [95 %] | ceiling | share of ceiling [95 %] "
        "| frames |",
        "|---|---|---|---|---|---|---|---|---|", *rows, "",
        "## The paper's finding on the randomised test worlds (same top-down map)", "",
        paper_finding(doc["same_track_distribution"].get("topdown", {}).get("topdown_frame"),
                      doc["same_track_distribution"].get("imageplane", {}).get("topdown_frame")), "",
    ]
    if drives:
        lines += ["## Top-down network driving the unseen tracks (MPPI on its maps)", "",
                  "| survey | target m/s | laps completed / attempted | failures | avg lap (s) | wall (s) |",
                  "|---|---:|---|---|---:|---:|", *drives, ""]
    if errors:
        lines += ["## What the flat-ground labels get wrong in these worlds (truth, per frame, averaged)", "",
                  "| world | median error (m) | 90th percentile (m) | median error (full-res px) |",
                  "|---|---:|---:|---:|", *errors, ""]
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")
    (out / "report.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print("\n".join(lines))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    h = sub.add_parser("heldout", help="synthesise, label, evaluate and drive on held-out surveys")
    h.add_argument("--out", required=True)
    h.add_argument("--survey", action="append", default=[], help="a held-out survey (repeat)")
    h.add_argument("--runs", type=int, default=4)
    h.add_argument("--seconds", type=float, default=30.0)
    h.add_argument("--hz", type=float, default=10.0)
    h.add_argument("--seed", type=int, default=0)
    h.add_argument("--workers", type=int, default=2)
    h.add_argument("--laps", type=int, default=10)
    h.add_argument("--speed", type=float, default=6.0)
    h.add_argument("--drive-args", default=os.environ.get("DRIVE_ARGS", "--rollouts 768 --horizon 60"))
    r = sub.add_parser("report", help="write OUT/report.md and OUT/report.json")
    r.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    heldout(args) if args.cmd == "heldout" else report(args)


if __name__ == "__main__":
    main()
