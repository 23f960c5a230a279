"""Build the Blender extension: stage the add-on, bundle wheels, build and validate with Blender's own tool.

    python blender_addon/build.py [--wheels all|current|none] [--out build/addon] [--split-platforms]

Wheels (pycolmap, xatlas, OpenEXR at the versions pinned in constraints.txt) are downloaded from
PyPI with `pip download --only-binary=:all: --no-deps` per platform and Python (3.11: Blender
4.2-5.0, 3.13: Blender 5.1+) into OUT/wheels, a cache reused by later builds (never committed).
numpy is not bundled: Blender ships it. A combination without a published wheel is skipped and
listed. With ``--split-platforms`` (what `make addon` does) Blender's tool writes one zip per
platform holding only that platform's wheels (an artist downloads the one for their machine),
else one zip with every platform's wheels. Building and validating use `blender_ext.py`, the
extension tool inside the `bpy` module (what `blender --command extension build|validate`
runs), executed as a plain script, so no Blender binary is needed. Zips are written into a
temporary folder, validated, and renamed into place; their sizes are printed.

Runs outside Blender: standard library only (tomllib, zipfile, subprocess).
"""
from __future__ import annotations

import argparse
import ast
import importlib.util
import os
import platform
import re
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

SOURCE = Path(__file__).resolve().parent
REPO = SOURCE.parent
BUNDLED = ("pycolmap", "xatlas", "openexr")
PYTHONS = ("3.11", "3.13")
# Blender platform -> pip platform tags accepted for it (pip matches any of them).
PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
    "macos-arm64": ("macosx_11_0_arm64", "macosx_12_0_arm64", "macosx_13_0_arm64", "macosx_14_0_arm64"),
    "macos-x64": ("macosx_10_15_x86_64", "macosx_11_0_x86_64", "macosx_12_0_x86_64", "macosx_13_0_x86_64"),
    "windows-x64": ("win_amd64",),
}
# Top-level packages the add-on must never import by absolute name (inside Blender it is bl_ext.<repo>.<id>).
FORBIDDEN_IMPORTS = ("blender_addon", "colmap_bridge", "bl_ext")


class BuildError(Exception):
    pass


@dataclass
class BuildResult:
    zips: dict[str, Path]  # Blender platform ("linux-x64"), or "all" for a zip with every platform's wheels
    wheels: list[Path]
    platforms: list[str]
    missing: list[str]  # "package cp3xx platform" combinations without a wheel
    validation: str

    @property
    def zip_path(self) -> Path:
        """The one zip of a build that was not split (the first zip otherwise)."""
        return next(iter(self.zips.values()))


def zip_sizes(path: Path) -> tuple[int, int]:
    """(bytes on disk, bytes of its files once extracted) of a zip."""
    import zipfile

    with zipfile.ZipFile(path) as z:
        return path.stat().st_size, sum(i.file_size for i in z.infolist())


def _platform_of(zip_name: str, stem: str) -> str:
    """'colmap_bridge-0.1.0-linux_x64.zip' -> 'linux-x64' (blender_ext's split names)."""
    return zip_name[len(stem) + 1:-len(".zip")].replace("_", "-")


def pins(constraints: Path = REPO / "constraints.txt") -> dict[str, str]:
    """name -> exact version from constraints.txt (names lower-case)."""
    found = {}
    for line in constraints.read_text().splitlines():
        match = re.match(r"^\s*([A-Za-z0-9_.-]+)==([^\s#;]+)", line)
        if match:
            found[match.group(1).lower()] = match.group(2)
    return found


def blender_ext_script() -> Path:
    """blender_ext.py from the installed bpy module (located without importing bpy)."""
    spec = importlib.util.find_spec("bpy")
    roots = list(spec.submodule_search_locations or []) if spec else []
    for root in roots:
        for candidate in sorted(Path(root).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py")):
            return candidate
    raise BuildError("blender_ext.py not found: install the bpy module (pip install bpy) to build the extension")


def check_relative_imports(source: Path = SOURCE) -> list[str]:
    """'file:line: import X' for every absolute import of the add-on itself or of the bridge."""
    problems = []
    for path in sorted(source.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                if name.split(".")[0] in FORBIDDEN_IMPORTS:
                    problems.append(f"{path.relative_to(source.parent)}:{node.lineno}: import {name}")
    return problems


def current_platform() -> str:
    machine = {"x86_64": "x64", "amd64": "x64", "arm64": "arm64", "aarch64": "arm64"}.get(platform.machine().lower())
    system = {"linux": "linux", "darwin": "macos", "windows": "windows"}.get(platform.system().lower())
    return f"{system}-{machine}"


def download_wheels(cache: Path, platforms: list[str], pythons=PYTHONS) -> tuple[list[Path], list[str]]:
    """Download (or reuse from `cache`) one wheel per package, platform and Python."""
    cache.mkdir(parents=True, exist_ok=True)
    versions = pins()
    wheels, missing = [], []
    for name in BUNDLED:
        version = versions[name]
        for blender_platform in platforms:
            for python in pythons:
                tag = "cp" + python.replace(".", "")
                found = _cached(cache, name, version, tag, blender_platform)
                if found is None:
                    command = [sys.executable, "-m", "pip", "download", f"{name}=={version}", "--only-binary=:all:",
                               "--no-deps", "--python-version", python, "--implementation", "cp", "-d", str(cache),
                               "--disable-pip-version-check", "-q"]
                    for pip_platform in PLATFORMS[blender_platform]:
                        command += ["--platform", pip_platform]
                    subprocess.run(command, capture_output=True, text=True)
                    found = _cached(cache, name, version, tag, blender_platform)
                if found is None:
                    missing.append(f"{name}=={version} {tag} {blender_platform}")
                else:
                    wheels.append(found)
    return sorted(set(wheels)), missing


def _cached(cache: Path, name: str, version: str, tag: str, blender_platform: str) -> Path | None:
    stem = re.sub(r"[-_.]+", "_", name).lower()
    for wheel in sorted(cache.glob("*.whl")):
        parts = wheel.stem.split("-")
        if len(parts) < 5 or parts[0].lower() != stem or parts[1] != version:
            continue
        python_tags, abi_tags, platform_tags = parts[-3].split("."), parts[-2], parts[-1].split(".")
        if tag not in python_tags and not (abi_tags == "abi3" and any(_cp(p) <= _cp(tag) for p in python_tags)):
            continue
        if any(p in PLATFORMS[blender_platform] or _same_family(p, blender_platform) for p in platform_tags):
            return wheel
    return None


def _cp(tag: str) -> tuple[int, int]:
    """'cp311' -> (3, 11), for comparing abi3 wheels' minimum Python."""
    digits = tag[2:] if tag.startswith("cp") and tag[2:].isdigit() else "0"
    return int(digits[:1]), int(digits[1:] or 0)


def _same_family(wheel_platform: str, blender_platform: str) -> bool:
    system, machine = blender_platform.split("-")
    arch = {"x64": ("x86_64", "amd64"), "arm64": ("arm64", "aarch64")}[machine]
    family = {"linux": "manylinux", "macos": "macosx", "windows": "win"}[system]
    return wheel_platform.startswith(family) and wheel_platform.endswith(arch) or (
        system == "macos" and wheel_platform.startswith("macosx") and wheel_platform.endswith("universal2"))


def stage(staging: Path, wheels: list[Path], platforms: list[str]) -> Path:
    """Copy the add-on to `staging` with the wheels, and write its manifest's wheels and platforms."""
    if staging.exists():
        shutil.rmtree(staging)
    shutil.copytree(SOURCE, staging, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "build.py"))
    manifest_path = staging / "blender_manifest.toml"
    text = manifest_path.read_text(encoding="utf-8")
    tomllib.loads(text)  # the source manifest must parse before anything is added to it
    if wheels:
        (staging / "wheels").mkdir()
        for wheel in wheels:
            shutil.copy2(wheel, staging / "wheels" / wheel.name)
        # Top-level keys must come before the first table ([permissions]).
        listing = "wheels = [\n" + "".join(f'  "./wheels/{w.name}",\n' for w in wheels) + "]\n"
        listing += "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]\n\n"
        head, table, rest = text.partition("\n[")
        text = head + "\n" + listing + table.lstrip("\n") + rest
        manifest_path.write_text(text if table else head + "\n" + listing, encoding="utf-8")
    return staging


def run_blender_ext(*args: str) -> str:
    """Run Blender's extension tool; raise BuildError with its output when it fails."""
    done = subprocess.run([sys.executable, str(blender_ext_script()), *args], capture_output=True, text=True)
    output = (done.stdout + done.stderr).strip()
    if done.returncode != 0 or "FATAL_ERROR" in output:
        raise BuildError(f"blender_ext {args[0]} failed:\n{output}")
    return output


WHEEL_CACHE = REPO / "build" / "addon" / "wheels"


def build(out: Path = REPO / "build" / "addon", wheels: str = "all", split_platforms: bool = False,
          wheel_cache: Path | None = None) -> BuildResult:
    """Build and validate the extension zip(s) in `out`; wheels: 'all', 'current' (this platform) or
    'none', downloaded into (or reused from) ``wheel_cache`` (default OUT/wheels)."""
    problems = check_relative_imports()
    if problems:
        raise BuildError("absolute imports (the add-on is imported as bl_ext.<repo>.<id>):\n" + "\n".join(problems))
    platforms = {"all": list(PLATFORMS), "current": [current_platform()], "none": []}[wheels]
    found, missing = download_wheels(wheel_cache or out / "wheels", platforms) if platforms else ([], [])
    # A platform without pycolmap cannot run the importer: it is left out, with its other wheels.
    covered = [p for p in platforms if any(_has_platform(w, p) for w in found if w.name.startswith("pycolmap"))]
    found = [w for w in found if any(_has_platform(w, p) for p in covered)]
    staging = stage(out / "stage" / "colmap_bridge", found, covered)
    manifest = tomllib.loads((staging / "blender_manifest.toml").read_text(encoding="utf-8"))
    stem = f"{manifest['id']}-{manifest['version']}"
    scratch = out / f".build-{os.getpid()}"
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir(parents=True)
    try:
        args = ["build", "--source-dir", str(staging)]
        if split_platforms and covered:
            args += ["--split-platforms", "--output-dir", str(scratch)]
        else:
            args += ["--output-filepath", str(scratch / f"{stem}.zip")]
        run_blender_ext(*args)
        built = sorted(scratch.glob("*.zip"))
        if not built:
            raise BuildError(f"blender_ext build wrote no zip into {scratch}")
        validation = "\n".join(run_blender_ext("validate", str(z)) for z in built)
        zips = {}
        for z in built:
            final = out / z.name
            os.replace(z, final)
            zips[_platform_of(z.name, stem) if split_platforms and covered else "all"] = final
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return BuildResult(zips, found, covered, missing, validation)


def _has_platform(wheel: Path, blender_platform: str) -> bool:
    return any(p in PLATFORMS[blender_platform] or _same_family(p, blender_platform)
               for p in wheel.stem.split("-")[-1].split("."))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--wheels", choices=("all", "current", "none"), default="all")
    parser.add_argument("--out", type=Path, default=REPO / "build" / "addon")
    parser.add_argument("--split-platforms", action="store_true", help="one zip per platform")
    args = parser.parse_args(argv)
    try:
        result = build(args.out, args.wheels, args.split_platforms)
    except BuildError as error:
        print(f"build: error: {error}", file=sys.stderr)
        return 2
    print(f"wheels: {len(result.wheels)}  platforms: {', '.join(result.platforms) or 'none (pure Python)'}")
    for combination in result.missing:
        print(f"  no wheel published: {combination}")
    print(result.validation)
    for platform_name, path in result.zips.items():
        packed, unpacked = zip_sizes(path)
        print(f"extension {platform_name:12s} {path}  {packed / 2**20:6.1f} MB ({unpacked / 2**20:.1f} MB extracted)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
