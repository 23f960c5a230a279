"""The parser fuzzing of tests/test_fuzz.py, run longer: how many mutated files each reader saw, how
many it refused with a clear one-line error, and every finding (a traceback, a message naming no
file, a reader that wrote into its folder).

    .venv/bin/python benchmarks/bench_fuzz.py [--examples 400] [--seed 15] [--targets tka,manifest.json]

The files are the real ones the tests use: the synthetic capture (640x512, made here) with its .tka
files and rig.toml, the workspace import-rig makes of it (model .bin and .txt, workspace.json), a
depth and a normal map, an output manifest and PLY files as the bridge writes them, Willson's Tsai
file and dinoSparseRing's K/R/t file from tests/data. Exit code 1 when anything was found; a
reader that hangs (CASE_TIMEOUT_S in tests/fixtures/fuzz_support.py) ends the run with its traceback.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("GLOG_minloglevel", "2")

from tests.fixtures.fuzz_support import build_targets, fuzz  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=400, help="mutations per file (CI runs 40)")
    ap.add_argument("--seed", type=int, default=15)
    ap.add_argument("--targets", help="comma list of target names (default: all)")
    args = ap.parse_args()

    from colmap_bridge import import_rig
    from samples.synthetic import synthesize_capture

    with tempfile.TemporaryDirectory(prefix="bench_fuzz_") as tmp:
        tmp = Path(tmp)
        capture = synthesize_capture(tmp / "cap", width=640, height=512)
        workspace = import_rig(capture, tmp / "ws").workspace
        (tmp / "files").mkdir()
        targets = build_targets(tmp / "files", capture, workspace, REPO / "tests" / "data")
        if args.targets:
            wanted = {t.strip() for t in args.targets.split(",")}
            targets = [t for t in targets if t.name in wanted]
        print(f"{len(targets)} files x {args.examples} mutations, seed {args.seed}; load {os.getloadavg()}")
        print(f"{'file':<26}{'cases':>7}{'refused':>9}{'read':>7}{'findings':>10}{'s':>8}  mutations")
        total_cases, findings = 0, []
        t_all = time.perf_counter()
        for target in targets:
            t0 = time.perf_counter()
            found = fuzz(target, tmp, max_examples=args.examples, seed=args.seed)
            seconds = time.perf_counter() - t0
            total_cases += found.cases
            findings += found.found
            kinds = ", ".join(f"{k} {n}" for k, n in sorted(found.by_kind.items()))
            print(f"{target.name:<26}{found.cases:>7}{found.rejected:>9}{found.cases - found.rejected:>7}"
                  f"{len(found.found):>10}{seconds:>8.1f}  {kinds}")
        print(f"\n{total_cases} cases in {time.perf_counter() - t_all:.1f} s, {len(findings)} distinct finding(s); "
              f"load {os.getloadavg()}")
        for f in findings:
            print(f"  {f['target']}: {f['mutation'][:80]}\n      -> {f['problem']}")
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())
