"""Ground truth of a committed sample, regenerated on demand from its sample.json.

Rendering is slow and the images are committed; calibration and ground truth are cheap and
deterministic, so they are rebuilt into a cache folder keyed by the settings instead of being
stored twice.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from colmap_bridge import atomic

from .generate import SampleSettings, generate

REPO = Path(__file__).resolve().parents[2]
DEFAULT_CACHE = REPO / "build" / "ground_truth"


def settings_of(sample_dir: str | Path) -> SampleSettings:
    doc = json.loads((Path(sample_dir) / "sample.json").read_text())
    doc.pop("generator", None)
    return SampleSettings(**doc)


def ensure_ground_truth(sample_dir: str | Path, cache: str | Path = DEFAULT_CACHE) -> Path:
    """Folder holding the sample's regenerated calib/, tsai/, markers/markers.txt and ground_truth/."""
    sample_dir = Path(sample_dir)
    settings = settings_of(sample_dir)
    key = hashlib.sha256((sample_dir / "sample.json").read_bytes()).hexdigest()[:12]
    out = Path(cache) / f"{sample_dir.name}-{key}"
    if not (out / "sample.json").is_file():
        with atomic.atomic_dir(out) as tmp:
            generate(tmp, settings, render=False)
    return out
