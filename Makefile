# Two entry points: `make demo` and `make test`. Both create .venv from python3.11 if needed; `make env`
# (and so `make demo`) also compiles the numba kernels once (samples/warm.py).
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
# the numba kernels compiled into their caches (samples/warm.py); redone when a source file changes,
# since each kernel's cache is keyed by its file
WARM := $(VENV)/.kernels-stamp
DEMO := build/demo

.PHONY: demo test env clean addon

env: $(WARM)

$(STAMP): pyproject.toml constraints.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -e '.[blender,dev]'
	@touch $(STAMP)

$(WARM): $(STAMP) $(shell find colmap_bridge samples -name '*.py' -not -path '*/__pycache__/*')
	$(PY) -m samples.warm
	@touch $(WARM)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(WARM)
	$(PY) -m samples.demo $(DEMO)

clean:
	rm -rf build .pytest_cache

# The Blender extension, one zip per platform (Linux, macOS arm64/x64, Windows) with that platform's
# pycolmap, xatlas and OpenEXR wheels (Python 3.11 and 3.13), in build/addon/; the wheels are
# downloaded from PyPI once and cached in build/addon/wheels. Each zip's size is printed.
addon: $(STAMP)
	$(PY) blender_addon/build.py --wheels all --split-platforms --out build/addon
