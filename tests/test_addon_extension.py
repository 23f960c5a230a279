"""The extension zip: Blender's own build and validate accept it; installed headless it works."""
import shutil
import sys
import zipfile

import pytest

pytest.importorskip("bpy")

from blender_addon import build  # noqa: E402
from tests.fixtures import addon_support  # noqa: E402


@pytest.fixture(scope="module")
def extension(tmp_path_factory):
    # Without wheels: offline and fast; `make addon` bundles them for every platform.
    return build.build(tmp_path_factory.mktemp("addon"), wheels="none")


def test_zip_is_built_and_validated_by_blender_ext(extension):
    assert extension.zip_path.name == "colmap_bridge-0.1.0.zip"
    assert "Success parsing TOML" in extension.validation
    names = set(zipfile.ZipFile(extension.zip_path).namelist())
    assert {"blender_manifest.toml", "__init__.py", "cli.py", "io/plan.py", "blender/scene.py"} <= names
    assert not any("__pycache__" in n or n.endswith("build.py") for n in names)
    assert not list(extension.zip_path.parent.glob(".*partial*"))
    assert build.check_relative_imports() == []


def test_validation_rejects_a_bad_manifest(tmp_path):
    staged = build.stage(tmp_path / "colmap_bridge", [], [])
    manifest = staged / "blender_manifest.toml"
    manifest.write_text(manifest.read_text().replace('blender_version_min = "4.2.0"', ""))
    with pytest.raises(build.BuildError, match="blender_version_min"):
        build.run_blender_ext("validate", str(staged))


def test_absolute_imports_are_found(tmp_path):
    source = tmp_path / "addon"
    shutil.copytree(build.SOURCE, source, ignore=shutil.ignore_patterns("__pycache__"))
    (source / "io" / "bad.py").write_text("import os\nfrom blender_addon.io import plan\n")
    assert build.check_relative_imports(source) == ["addon/io/bad.py:2: import blender_addon.io"]


def test_manifest_lists_wheels_and_platforms(tmp_path):
    wheel = tmp_path / "pycolmap-4.2.1-cp311-cp311-manylinux_2_28_x86_64.whl"
    wheel.write_bytes(b"")
    staged = build.stage(tmp_path / "colmap_bridge", [wheel], ["linux-x64"])
    import tomllib

    manifest = tomllib.loads((staged / "blender_manifest.toml").read_text())
    assert manifest["wheels"] == [f"./wheels/{wheel.name}"] and manifest["platforms"] == ["linux-x64"]
    assert manifest["permissions"]["files"] and (staged / "wheels" / wheel.name).is_file()
    assert build._cached(tmp_path, "pycolmap", "4.2.1", "cp311", "linux-x64") == wheel
    assert build._cached(tmp_path, "pycolmap", "4.2.1", "cp313", "linux-x64") is None


def test_installed_extension_imports_reconstructs_and_runs_the_cli(extension, tmp_path):
    fake = tmp_path / "fake_bridge.py"
    fake.write_text("print('reconstruct 1/2', flush=True)\nprint('2/2 done')\n")
    blend = tmp_path / "scene.blend"
    user = tmp_path / "user"
    user.mkdir()
    # PYTHONPATH empty: the add-on can only come from the installed zip.
    out = addon_support.run_script("install_extension.py", extension.zip_path, addon_support.sample_workspace(),
                                   fake, blend, env={"BLENDER_USER_RESOURCES": str(user), "PYTHONPATH": ""})
    assert out["installed"] == ["FINISHED"] and out["enabled"] and out["panel"] and out["cli_registered"]
    assert out["addon_file"].startswith(str(user))
    assert out["import"] == ["FINISHED"] and out["cameras"] == ["1A", "1B", "1C", "2A", "2B", "2C"]
    assert out["reconstruct"] == ["FINISHED"] and out["status"] == "2/2 done"
    assert out["cameras_after_reconstruct"] == out["cameras"]
    assert out["cli"] == 0 and blend.is_file()
    assert out["unregistered"]  # disabling removes the panel and the scene settings again
    assert sys.executable  # the same interpreter (and bpy) as the tests


@pytest.fixture(scope="module")
def platform_zips(tmp_path_factory):
    """Blender's split-platforms build with this platform's wheels from PyPI (cached in
    build/addon/wheels, as `make addon` caches them: only the first run downloads)."""
    return build.build(tmp_path_factory.mktemp("split"), wheels="current", split_platforms=True,
                       wheel_cache=build.WHEEL_CACHE)


def test_split_build_writes_one_zip_per_platform_with_only_its_wheels(platform_zips):
    here = build.current_platform()
    assert list(platform_zips.zips) == [here] == platform_zips.platforms
    path = platform_zips.zips[here]
    assert path.name == f"colmap_bridge-0.1.0-{here.replace('-', '_')}.zip" and path.is_file()
    assert not list(path.parent.glob(".build-*"))
    with zipfile.ZipFile(path) as z:
        wheels = [n for n in z.namelist() if n.endswith(".whl")]
        manifest = z.read("blender_manifest.toml").decode()
    assert {w.split("/")[1].split("-")[0].lower() for w in wheels} == {"pycolmap", "xatlas", "openexr"}
    assert all(build._has_platform(build.Path(w), here) for w in wheels)
    assert f'platforms = ["{here}"]' in manifest
    packed, unpacked = build.zip_sizes(path)
    print(f"{path.name}: {packed / 2**20:.1f} MB, {unpacked / 2**20:.1f} MB extracted")
    assert 10 * 2**20 < packed < 150 * 2**20 and unpacked >= packed


def test_the_platform_zip_installs_offline_into_a_clean_profile_and_enables(platform_zips, tmp_path):
    user = tmp_path / "user"
    user.mkdir()
    path = platform_zips.zips[build.current_platform()]
    out = addon_support.run_script("install_platform_zip.py", path,
                                   env={"BLENDER_USER_RESOURCES": str(user), "PYTHONPATH": ""}, timeout=600)
    assert out["installed"] == ["FINISHED"] and out["enabled"] and out["panel"]
    assert out["addon_file"].startswith(str(user))
    # the bundled wheels were installed into the profile (Blender's own Python version only)
    assert all(out["bundled"][name] for name in ("pycolmap", "xatlas", "OpenEXR")), out["bundled"]
