"""A capture folder: calibration files (or a ``rig.toml``) and one or more frames of images.

Accepted layouts::

    capture/calib/calib_1A.tka ...            capture/rig.toml
    capture/frame_000/STEREO_1A_000.bmp ...   capture/STEREO_1A_000.bmp  (frames by number)

Images are named by the grammar of contract/image_names.py (``STEREO_<camera>_<frame>`` or
``TEXTURE_<camera>_<frame>``: the prefix gives the role), ``<camera>.<ext>`` inside a frame
folder, or as a K/R/t file lists them.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from ..calibration import CALIBRATION_SUFFIXES, ReaderOptions, read_calibration, sniff_format
from ..calibration.camera import CalibratedCamera
from ..contract import image_names
from ..errors import CaptureError
from . import frame_keys
from .capture_check import MissingPolicy, resolve_missing
from .images import image_size, is_image
from .model import Rig, Role
from .pairs import detect_pairs
from .rig_file import read_rig
from ..validation import check_fields, require

RIG_FILE = "rig.toml"
CALIBRATION_DIRS = ("calib", "calibration")
_EXPLICIT_TSAI = {".cal", ".tsai"}


@dataclass(frozen=True)
class CaptureFrame:
    key: str  # e.g. "000"; sorts in capture order
    images: dict[str, Path]  # camera name -> image file


@dataclass(kw_only=True)
class Capture:
    root: Path
    rig: Rig
    frames: list[CaptureFrame]
    calibration_files: list[Path] = field(default_factory=list)
    check_notes: list[str] = field(default_factory=list)  # frames or cameras the missing policy left out

    def image_name(self, path: Path) -> str:
        """Name of an image inside COLMAP's image folder (the capture root), posix."""
        return Path(path).relative_to(self.root).as_posix()

    def frame(self, key: str) -> CaptureFrame:
        for f in self.frames:
            if f.key == key:
                return f
        raise CaptureError(f"no frame {key!r} (the capture has {', '.join(f.key for f in self.frames)})", file=self.root, field="frames")


@dataclass(frozen=True, kw_only=True)
class CaptureOptions:
    reader: ReaderOptions = ReaderOptions()
    frames: tuple[str, ...] | None = None  # keys to keep; None = all
    missing: MissingPolicy = MissingPolicy.FAIL  # a frame without an image of some camera

    def validate(self) -> "CaptureOptions":
        check_fields(self)
        require(self.frames is None or len(self.frames) > 0, "frames", "some frame keys, or None for all", self.frames)
        return self


def _calibration_dir(root: Path) -> tuple[Path, bool]:
    for name in CALIBRATION_DIRS:
        if (root / name).is_dir():
            return root / name, True
    return root, False


def _read_cameras(root: Path, options: ReaderOptions) -> tuple[list[CalibratedCamera], list[Path]]:
    folder, dedicated = _calibration_dir(root)
    cameras: list[CalibratedCamera] = []
    files = []
    seen: dict[str, Path] = {}
    for path in sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")):
        if is_image(path) or path.name == RIG_FILE:
            continue
        fmt = sniff_format(path)
        suffix = path.suffix.lower()
        if fmt is None and suffix in _EXPLICIT_TSAI:
            fmt = "tsai"  # the reader says what is wrong with it
        elif fmt is None and dedicated and suffix in CALIBRATION_SUFFIXES:
            read_calibration(path, options)  # in calib/, an unreadable file is an error, not noise
        if fmt is None:
            continue
        for cam in read_calibration(path, options, fmt=fmt):
            if cam.name in seen:
                raise CaptureError(f"duplicate camera {cam.name!r}: also defined in {seen[cam.name]}", file=path, field="camera name")
            seen[cam.name] = path
            cameras.append(cam)
        files.append(path)
    if not cameras:
        raise CaptureError(
            f"no calibration found (expected {RIG_FILE}, a calib/ folder, or .tka, Tsai or *_par.txt files)", file=root)
    return cameras, files


def _image_folders(root: Path) -> list[Path]:
    skip = set(CALIBRATION_DIRS)
    return [root] + sorted(p for p in root.iterdir() if p.is_dir() and p.name not in skip and not p.name.startswith("."))


def _classify(path: Path, root: Path, cameras: dict[str, CalibratedCamera], by_image_name: dict[str, str]):
    """(frame key, camera, role or None) for one image, or None if it is no capture image."""
    folder_key = frame_keys.folder_key(path.parent.name) if path.parent != root else frame_keys.ROOT_KEY
    named = image_names.parse_stem(path.stem)
    if named:
        role = Role.parse(named.role, file=path, field="image name prefix")
        if named.camera not in cameras:
            raise CaptureError(f"image of camera {named.camera!r}, which the calibration does not have "
                               f"(cameras: {', '.join(cameras)})", file=path, field="image name")
        return named.frame, named.camera, role
    if path.name in by_image_name:
        return folder_key, by_image_name[path.name], None
    if path.stem in cameras and path.parent != root:
        return folder_key, path.stem, None
    return None


def _default_role(name: str) -> Role:
    # 3dMD naming: cameras 1A/1B, 2A/2B are stereo, 1C/2C texture
    return Role.TEXTURE if re.fullmatch(r"\d+C", name) else Role.STEREO


def load_capture(root: str | Path, options: CaptureOptions = CaptureOptions()) -> Capture:
    """Read and cross-check a capture folder; raises a :class:`CaptureError` naming what is wrong."""
    options.validate()
    root = Path(root)
    if not root.is_dir():
        raise CaptureError("capture folder does not exist", file=root)
    rig_path = root / RIG_FILE
    given_rig = read_rig(rig_path) if rig_path.is_file() else None
    if given_rig is not None:
        cameras_list, files = given_rig.cameras, [rig_path]
    else:
        cameras_list, files = _read_cameras(root, options.reader)
    cameras = {c.name: c for c in cameras_list}
    by_image_name = {c.image_name: c.name for c in cameras_list if c.image_name}

    frames: dict[str, dict[str, Path]] = {}
    prefix_roles: dict[str, tuple[Role, Path]] = {}
    for folder in _image_folders(root):
        found = [(p, _classify(p, root, cameras, by_image_name)) for p in sorted(folder.iterdir()) if is_image(p)]
        if folder != root and found and all(hit is None for _, hit in found):
            continue  # a folder of other pictures (markers, masks), not a frame
        for path, hit in found:
            if hit is None:
                if folder == root:
                    continue
                raise CaptureError("cannot tell which camera took this image (expected a name like "
                                   "STEREO_1A_000.bmp or <camera>.png)", file=path, field="image name")
            key, cam, role = hit
            images = frames.setdefault(key, {})
            if cam in images:
                raise CaptureError(f"second image of camera {cam} in frame {key} (first: {images[cam]})", file=path, field="image name")
            images[cam] = path
            if role is not None:
                prev = prefix_roles.setdefault(cam, (role, path))
                if prev[0] is not role:
                    raise CaptureError(f"camera {cam} is {role} here but {prev[0]} in {prev[1]}", file=path, field="image name prefix")
    if not frames:
        raise CaptureError("no images found for the calibrated cameras", file=root)
    keys = every_key = sorted(frames, key=lambda k: (len(k), k))
    if options.frames is not None:
        missing = [k for k in options.frames if k not in frames]
        if missing:
            raise CaptureError(f"no frame {missing[0]!r} (the capture has {', '.join(keys)})", file=root, field="frames")
        keys = [k for k in keys if k in options.frames]

    def hint(key: str, cam: str) -> str:
        example = next(iter(frames[key].values())).name
        role = prefix_roles.get(cam, (_default_role(cam),))[0].value
        return (f" (expected a file like {image_names.image_name(role, cam, key, Path(example).suffix)})"
                if image_names.parse_stem(Path(example).stem) else "")

    # skip-camera judges every frame of the capture, not only those selected, so that a run of one
    # frame (a batch task, a frame's import) has the same rig as the run over all of them
    judged = every_key if MissingPolicy(options.missing) is MissingPolicy.SKIP_CAMERA else keys
    kept, left_out, notes = resolve_missing(frames, judged, list(cameras), options.missing, hint)
    keys = [k for k in keys if k in kept]
    if left_out:
        cameras_list = [c for c in cameras_list if c.name not in left_out]
        for key in keys:
            frames[key] = {c: p for c, p in frames[key].items() if c not in left_out}

    sizes: dict[str, tuple[tuple[int, int], Path]] = {}
    for key in keys:
        for cam, path in frames[key].items():
            size = image_size(path)
            first = sizes.setdefault(cam, (size, path))
            if first[0] != size:
                raise CaptureError(f"image is {size[0]}x{size[1]} but {first[1].name} of the same camera is "
                                   f"{first[0][0]}x{first[0][1]}", file=path, field="image size")
    resolved = []
    for cam in cameras_list:
        (w, h), path = sizes[cam.name]
        if (cam.width and cam.width != w) or (cam.height and cam.height != h):
            raise CaptureError(f"image is {w}x{h} but the calibration {cam.source} says "
                               f"{cam.width or '?'}x{cam.height or '?'}", file=path, field="image size")
        resolved.append(cam.replace(width=w, height=h))

    if given_rig is not None:
        rig = Rig(cameras=resolved, roles={c.name: given_rig.roles[c.name] for c in resolved},
                  pairs=[p for p in given_rig.pairs if p.reference not in left_out and p.source not in left_out])
    else:
        roles = {c.name: prefix_roles[c.name][0] if c.name in prefix_roles else _default_role(c.name) for c in resolved}
        stereo = [c for c in resolved if roles[c.name] is Role.STEREO]
        rig = Rig(cameras=resolved, roles=roles, pairs=detect_pairs(stereo))
    return Capture(root=root, rig=rig, frames=[CaptureFrame(k, frames[k]) for k in keys], calibration_files=files,
                   check_notes=notes)
