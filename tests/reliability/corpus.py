"""Run extract over a corpus of damaged copies and classify every outcome (used by the tests and for the
reliability table in BENCHMARKS.md: ``python -m tests.reliability.corpus N [WxH [CHECK]]`` prints it for N seeds
per place, camera images of WxH pixels, extract's ``image_check`` CHECK: decode, the default, or full)."""

from __future__ import annotations

import json
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from tests.reliability.damage import Case, Clean, damage, frame_digests

KINDS = ("random_bytes", "truncate", "zero_index", "zero_connection")
FRACTIONS = (0.05, 0.2, 0.35, 0.5, 0.65, 0.8, 0.9)
SIZES = (64, 512, 4096)


def cases(formats: tuple[str, ...], seeds: int) -> list[Case]:
    """The corpus: random bytes (3 sizes x 7 places), truncations (7 places), zeroed index / connection records."""
    out = []
    for fmt in formats:
        for seed in range(seeds):
            out += [Case(fmt, "random_bytes", f, s, seed) for f in FRACTIONS for s in SIZES]
            out += [Case(fmt, "zero_index", 0.0, 64, seed), Case(fmt, "zero_connection", 0.0, 64, seed)]
        out += [Case(fmt, "truncate", f, 0, 0) for f in FRACTIONS]
    return out


@dataclass
class Tally:
    """What happened to the damaged copies of one format."""

    cases: int = 0
    clear_errors: int = 0          # failed with a one-line reason naming the file
    unclear_errors: int = 0        # failed with a multi-line or unnamed message
    recovered_reported: int = 0    # done, something lost, and a warning says so
    unaffected: int = 0            # done, nothing lost (the damage hit bytes nothing reads, e.g. padding)
    silent: int = 0                # done, data lost or corrupt, no warning
    corrupt_frames_kept: int = 0   # frames whose bytes are not the original's (in done runs)
    logs_with_corrupt_kept: int = 0
    messages_lost: int = 0         # messages of the role topics not extracted (all of a failed log's)
    messages_total: int = 0
    errors: Counter[str] = field(default_factory=Counter)


def run_corpus(logs: dict[str, Path], clean: dict[str, Clean], work: Path, chosen: list[Case],
               image_check: str = "decode") -> dict[str, Tally]:
    """Damage a copy per case into ``work/in``, extract them all (with the undamaged logs; ``image_check`` as
    extract's) and classify."""
    from costmap_data.bags.config import ExtractConfig, ImageCheck
    from costmap_data.bags.extract import extract

    inputs = work / "in"
    by_run: dict[str, Case] = {}
    for case in chosen:
        damage(logs[case.fmt], case, inputs)
        by_run[case.name] = case
    config = ExtractConfig(image_check=ImageCheck(image_check))
    result = extract([inputs, *logs.values()], work / "out", config, workers=1)
    tallies = {fmt: Tally() for fmt in logs}
    for run in result.runs:
        case = next((c for rid, c in by_run.items() if run.run_id.endswith(rid)), None)
        if case is None:  # an undamaged log: must be complete
            assert run.status == "done", run.error
            continue
        _classify(tallies[case.fmt], run, clean[case.fmt])
    return tallies


def _classify(t: Tally, run: object, ref: Clean) -> None:
    t.cases += 1
    t.messages_total += sum(ref.extracted.values())
    if run.status == "failed":  # type: ignore[attr-defined]
        error: str = run.error  # type: ignore[attr-defined]
        one_line = "\n" not in error and "Traceback" not in error and run.source in error  # type: ignore[attr-defined]
        t.clear_errors += one_line
        t.unclear_errors += not one_line
        t.errors[error.split(": ", 1)[-1][:60]] += 1
        t.messages_lost += sum(ref.extracted.values())  # nothing of a failed log is written
        return
    out = Path(run.out_dir)  # type: ignore[attr-defined]
    report = json.loads((out / "extract_report.json").read_text())
    kept = frame_digests(out)
    corrupt = sum(d not in ref.frames for d in kept)
    t.corrupt_frames_kept += corrupt
    t.logs_with_corrupt_kept += corrupt > 0
    got = {topic: e["extracted"] for topic, e in report["topics"].items()}
    lost = sum(max(0, n - got.get(topic, 0)) for topic, n in ref.extracted.items())
    t.messages_lost += lost
    if not lost and not corrupt:
        t.unaffected += 1
    elif report["warnings"] and not corrupt:
        t.recovered_reported += 1
    else:
        t.silent += 1


def table(tallies: dict[str, Tally]) -> str:
    """Markdown rows: format | cases | clear errors | recovered + reported | unaffected | silent | corrupt kept |
    messages lost."""
    rows = ["| log format | damaged copies | clear error | read, loss reported | unaffected | silent failure "
            "| corrupt frames kept (logs) | role messages lost |", "|---|---|---|---|---|---|---|---|"]
    for fmt, t in tallies.items():
        pct = 100 * t.messages_lost / max(1, t.messages_total)
        rows.append(f"| {fmt} | {t.cases} | {t.clear_errors} | {t.recovered_reported} | {t.unaffected} | {t.silent} "
                    f"| {t.corrupt_frames_kept} ({t.logs_with_corrupt_kept}) | {t.messages_lost} ({pct:.1f} %) |")
    return "\n".join(rows)


if __name__ == "__main__":  # pragma: no cover - produces the BENCHMARKS.md table
    import tempfile

    from tests.reliability.damage import extract_clean, make_logs

    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    size = tuple(int(v) for v in sys.argv[2].split("x")) if len(sys.argv) > 2 else (96, 64)
    check = sys.argv[3] if len(sys.argv) > 3 else "decode"
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        logs = make_logs(root / "logs", (size[0], size[1]))
        ref = extract_clean(logs, root / "clean")
        tallies = run_corpus(logs, ref, root / "corpus", cases(tuple(logs), seeds), check)
        print(table(tallies))
        for fmt, t in tallies.items():
            print(fmt, dict(t.errors.most_common(8)))
