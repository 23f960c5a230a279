# Two entry points: `make demo` and `make test`. Both create .venv from python3.11 if needed.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
DEMO := build/demo

.PHONY: demo test env clean addon

env: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -e '.[blender,dev]'
	@touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	$(PY) -m samples.demo $(DEMO)

clean:
	rm -rf build .pytest_cache

# The Blender extension zip with pycolmap, xatlas and OpenEXR wheels for Linux, macOS and Windows
# (Python 3.11 and 3.13), in build/addon/; wheels are cached in build/addon/wheels.
addon: $(STAMP)
	$(PY) blender_addon/build.py --wheels all --out build/addon
