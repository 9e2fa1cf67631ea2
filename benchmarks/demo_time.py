"""Wall time of ``fls demo`` (what ``make demo`` runs after the install) in a fresh folder, stage by stage.
Target: at most 60 s on 2 cores.

The stages are timed from the moment ``fls demo`` prints each stage's header; stage 3 runs the
Constrained and Normal collections side by side, one process each.

    MUJOCO_GL=egl python benchmarks/demo_time.py
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time

TARGET_S = 60.0


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        marks: list[tuple[str, float]] = []
        process = subprocess.Popen(
            [sys.executable, "-P", "-m", "lerobot_fls.cli", "demo", "--out", tmp],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        assert process.stdout is not None  # stdout=PIPE
        for line in process.stdout:
            if line.startswith("== "):
                marks.append((line[3:].strip(), time.perf_counter() - start))
        if process.wait():
            raise SystemExit(f"fls demo failed (exit {process.returncode})")
        total_s = time.perf_counter() - start
    for (name, begin), (_, end) in zip(marks, [*marks[1:], ("", total_s)], strict=True):
        if not name.startswith("done"):
            print(f"{end - begin:6.1f} s  {name}")
    print(
        f"fls demo: {total_s:.1f} s (target <= {TARGET_S:.0f} s: {'met' if total_s <= TARGET_S else 'NOT met'})"
    )


if __name__ == "__main__":
    main()
