# acdc-edge: `make run` (the main job on the simulated D435i) and `make test` (the suite).
# Each target does its own set-up: the virtual environment, the system's libusb (only
# when missing, and only where we may install it), the install with the native build.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMPS := .stamps
OUT    ?= out
SHELL  := /bin/bash

NATIVE_SOURCES := $(wildcard native/*.cpp native/src/*.cpp native/include/acdc/*.hpp) CMakeLists.txt pyproject.toml
# The editable install maps the package's files when it is made: a new module or
# subpackage (a folder's mtime changes) needs it made again.
PACKAGE_DIRS := $(shell find acdc_edge -type d -not -name __pycache__)

.PHONY: run test lint bench sanitize clean distclean

run: $(STAMPS)/runtime
	$(PY) -m acdc_edge run --device sim --out $(OUT)/run

test: $(STAMPS)/dev
	$(PY) -m ruff check acdc_edge export tests bench docs
	$(PY) -m pytest -q -n 2 --dist loadfile

bench: $(STAMPS)/dev
	$(PY) bench/run_all.py

lint: $(STAMPS)/dev
	$(PY) -m ruff check acdc_edge export tests bench docs

# The extension built with AddressSanitizer + UBSan into build/asan; tests/test_sanitizers.py
# runs the native tests against it.
sanitize: $(STAMPS)/dev
	$(PY) -m pytest -q tests/test_sanitizers.py

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip

# pyrealsense2 and pyusb need the system's libusb-1.0; install it only when missing.
$(STAMPS)/libusb:
	@mkdir -p $(STAMPS)
	@if ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  echo "libusb-1.0 present"; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  apt-get install -y -q libusb-1.0-0 >/dev/null || (apt-get update -q >/dev/null && apt-get install -y -q libusb-1.0-0 >/dev/null); \
	elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then \
	  sudo apt-get install -y -q libusb-1.0-0 >/dev/null; \
	else \
	  echo "warning: libusb-1.0 is missing and cannot be installed here (not root);"; \
	  echo "         live RealSense cameras and .db3 playback need it: apt-get install libusb-1.0-0"; \
	fi
	@touch $@

# The runtime: numpy, OpenCV, onnxruntime, pyrealsense2 and the native extension.
$(STAMPS)/runtime: $(VENV)/bin/python $(STAMPS)/libusb $(NATIVE_SOURCES) $(PACKAGE_DIRS)
	@mkdir -p $(STAMPS)
	$(PIP) install -q scikit-build-core pybind11 ninja
	$(PIP) install -q --no-build-isolation -e ".[realsense]"
	@touch $@

# Development: the runtime plus the torch side (CPU torch from this disk), test tools, and
# the optional extras the tests exercise (Open3D maps, rosbags, rerun-sdk).
$(STAMPS)/dev: $(STAMPS)/runtime export/pyproject.toml
	$(PIP) install -q "torch==2.13.0"
	$(PIP) install -q -e ".[test,map,ros,rerun]" --no-build-isolation
	$(PIP) install -q -e ./export --no-deps
	$(PIP) install -q "onnx>=1.15" "onnxslim>=0.1" "tensorboard>=2.14" "matplotlib>=3.7" "pytest-xdist>=3"
	@touch $@

clean:
	rm -rf build $(STAMPS) $(OUT) .pytest_cache .ruff_cache

distclean: clean
	rm -rf $(VENV)
