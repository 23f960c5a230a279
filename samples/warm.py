"""Compile the pipeline's numba kernels into their on-disk caches (``make env`` runs it once).

    python -m samples.warm

Every kernel is ``@njit(cache=True)``: the first call on a fresh clone compiles it (minutes of CPU for
all of them) and stores the machine code in ``__pycache__``; later processes load it. Compiling is part
of building the environment, not of the first reconstruction, so ``make env`` calls this: ``reconstruct``
with ground truth on the committed sample at a small image size (the kernels are compiled per argument
type, not per size, so the full-size run finds them all), into a temporary folder that is removed.
A kernel whose cache is already valid is only loaded, so a rerun costs the small reconstruction alone.
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

SAMPLE = Path(__file__).resolve().parent / "face_rig"
WARM_IMAGE_SIZE = 320  # small enough to match in seconds, large enough for every stage to find surface


def warm(size: int = WARM_IMAGE_SIZE) -> float:
    """Run the pipeline once at ``size`` px (longest side); the CPU seconds it took."""
    from colmap_bridge.pipeline import ReconstructOptions, reconstruct
    from samples.generator.ground_truth import ensure_ground_truth

    c = time.process_time()
    gt = ensure_ground_truth(SAMPLE) / "ground_truth"
    with tempfile.TemporaryDirectory(prefix="colmap-bridge-warm-") as tmp:
        reconstruct(SAMPLE, Path(tmp) / "out", ReconstructOptions(gt=gt, max_image_size=size))
    return time.process_time() - c


def main() -> int:
    t = time.perf_counter()
    cpu = warm()
    print(f"numba kernels compiled and cached ({time.perf_counter() - t:.1f} s wall, {cpu:.1f} s CPU in this process)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
