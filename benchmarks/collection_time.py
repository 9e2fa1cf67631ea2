"""Wall time of the paper's collection protocol: 12 demonstrations (3 source pegs x 4 trials) per mode,
stored as LeRobotDatasets, on this machine. Target: at most 3 minutes per mode.

    MUJOCO_GL=egl python benchmarks/collection_time.py [--seed 0]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from lerobot_fls.collect import MODES, collect, run_exemplar

TARGET_S = 180.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        constraints, u = run_exemplar(Path(tmp) / "constraints.json", seed=args.seed)
        print(
            f"exemplar ({len(u)} frames, {len(constraints.phases)} phases): {time.perf_counter() - start:.1f} s"
        )
        for mode in MODES:
            report = collect(
                mode, constraints, Path(tmp) / mode, f"local/{mode}", seed=args.seed, progress=False
            )
            frames = sum(e["frames"] for e in report.episodes)
            failures = sum(report.failures_per_peg.values())
            verdict = "met" if report.seconds <= TARGET_S else "NOT met"
            print(
                f"{mode}: {report.kept} demonstrations ({frames} frames, {failures} failed attempts) in "
                f"{report.seconds:.1f} s = {report.seconds / TARGET_S:.2f} x the {TARGET_S:.0f} s target ({verdict}); "
                f"{frames / report.seconds:.0f} recorded frames/s"
            )


if __name__ == "__main__":
    main()
