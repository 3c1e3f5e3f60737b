# Path Motion Matching: set-up, tests, demo, package, benchmarks.
# Every target creates (or reuses) the virtual environment .venv first.

PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
DIST ?= dist
# Per-platform extension zips; scipy wheels for Blender's Pythons (3.11, 3.13) are cached in WHEELS.
PLATFORMS ?= linux-x64 windows-x64 macos-arm64 macos-x64
WHEELS ?= wheels
STAMP := $(VENV)/.installed-$(shell cat requirements-dev.txt | cksum | cut -d' ' -f1)
BLENDER_SCRIPTS = $(VENV)/lib/python3.11/site-packages/bpy/5.0/scripts
BLENDER_EXT = $(PY) $(BLENDER_SCRIPTS)/addons_core/bl_pkg/cli/blender_ext.py
VALID_TAGS = --valid-tags=$(BLENDER_SCRIPTS)/modules/_bpy_internal/extensions/tags.py
# System libraries the bpy wheel links against (BLENDER_NOTES 4.3).
SYSTEM_LIBS := libx11-6 libxrender1 libxfixes3 libxi6 libxkbcommon0 libsm6 libice6 libgl1 libxext6

.PHONY: venv test test-core demo package validate wheels bench clean system-libs test-versions venv-bpy52 venv-bpy45

# The repo root on each venv's path (a .pth file in its site-packages, written every time,
# so that venvs made before it get it too): scripts run as `.venv/bin/python tools/batch_bake.py`
# or `benchmarks/run_all.py` import the shared development package devkit/ (and tools/,
# benchmarks/) with no sys.path inserts. The tests get the root from tests/pytest.ini.
DEV_PTH := path_motion_matching_dev.pth
dev_path = $(1) -c "import pathlib, sysconfig; pathlib.Path(sysconfig.get_paths()['purelib'], '$(DEV_PTH)').write_text('$(CURDIR)\n')"

venv: $(STAMP)
	@$(call dev_path,$(PY))

$(STAMP): requirements-dev.txt
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found; install Python 3.11 or run make PYTHON=/path/to/python3.11"; exit 1; }
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements-dev.txt
	@$(MAKE) --no-print-directory system-libs
	@touch $@

system-libs:
	@$(PY) -c "import bpy" 2>/dev/null || { \
	  echo "bpy cannot load its system libraries; installing: $(SYSTEM_LIBS)"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -q && $$SUDO apt-get install -y -q $(SYSTEM_LIBS); \
	  $(PY) -c "import bpy"; }

# Two workers (pytest-xdist). --dist loadgroup: each test file is one group, run on one worker
# (its module fixtures, such as its built database, made once there), except the heavy files
# that tests/conftest.py (GROUPS) cuts into a few groups; groups go out heaviest first
# (--no-loadscope-reorder keeps conftest's order), so both workers stay busy to the end.
TEST_WORKERS ?= 2
test: venv
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder tests

# The numpy core alone (no Blender): tens of seconds.
test-core: venv
	$(PY) -m pytest -q tests/core

# The other supported Blenders, each in its own venv (requirements-bpy52.txt, -bpy45.txt):
# Blender 5.2 LTS (bpy 5.2.3, Python 3.13, numpy 2.x, no torch: the suite then checks the
# "install torch" message) and 4.5 LTS (bpy 4.5.17, Python 3.11). Python 3.13 is taken from
# PYTHON313, else python3.13 on the PATH, else pyenv's newest 3.13.
VENV52 := .venv-bpy52
VENV45 := .venv-bpy45
PYTHON45 ?= $(PYTHON)
STAMP52 := $(VENV52)/.installed-$(shell cat requirements-bpy52.txt | cksum | cut -d' ' -f1)
STAMP45 := $(VENV45)/.installed-$(shell cat requirements-bpy45.txt | cksum | cut -d' ' -f1)

venv-bpy52: $(STAMP52)
	@$(call dev_path,$(VENV52)/bin/python)
venv-bpy45: $(STAMP45)
	@$(call dev_path,$(VENV45)/bin/python)

$(STAMP52): requirements-bpy52.txt
	@root=$$(pyenv root 2>/dev/null || echo "$${PYENV_ROOT:-$$HOME/.pyenv}"); py=; \
	for c in $(PYTHON313) $$(command -v python3.13) $$(ls -d "$$root"/versions/3.13*/bin/python3.13 2>/dev/null | sort -rV); do \
	  if "$$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 13))' 2>/dev/null; then py=$$c; break; fi; \
	  test -z "$(PYTHON313)" || break; done; \
	if [ -z "$$py" ]; then \
	  echo "error: Python 3.13 (Blender 5.2's Python) not found: install it (pyenv install 3.13, or your"; \
	  echo "       system's python3.13 package) or run make test-versions PYTHON313=/path/to/python3.13"; exit 1; fi; \
	test -x $(VENV52)/bin/python || { echo "creating $(VENV52) with $$py"; "$$py" -m venv $(VENV52); }
	$(VENV52)/bin/python -m pip install -q --upgrade pip
	$(VENV52)/bin/python -m pip install -q -r requirements-bpy52.txt
	@$(MAKE) --no-print-directory system-libs PY=$(VENV52)/bin/python
	@touch $@

$(STAMP45): requirements-bpy45.txt
	@command -v $(PYTHON45) >/dev/null || { echo "error: $(PYTHON45) not found; install Python 3.11 or run make PYTHON45=/path/to/python3.11"; exit 1; }
	@test -x $(VENV45)/bin/python || $(PYTHON45) -m venv $(VENV45)
	$(VENV45)/bin/python -m pip install -q --upgrade pip
	$(VENV45)/bin/python -m pip install -q -r requirements-bpy45.txt
	@$(MAKE) --no-print-directory system-libs PY=$(VENV45)/bin/python
	@touch $@

# The two suites run side by side (one per core; about 5.5 min together here instead of 9
# one after the other), each into out/test-bpy52.log and out/test-bpy45.log, printed when
# done; the exit status says whether both passed. The linux-x64 scipy wheels the package
# tests need are fetched first, so the two never download them at the same time.
test-versions: venv-bpy52 venv-bpy45
	@$(VENV52)/bin/python tools/package.py --download-only --wheels $(WHEELS) --platforms linux-x64 >/dev/null
	@mkdir -p out; rc=0; \
	$(VENV52)/bin/python -m pytest -q tests >out/test-bpy52.log 2>&1 & p52=$$!; \
	$(VENV45)/bin/python -m pytest -q tests >out/test-bpy45.log 2>&1 & p45=$$!; \
	wait $$p52 || rc=1; \
	echo "== Blender 5.2 LTS: bpy 5.2.3, Python 3.13 ($(VENV52), out/test-bpy52.log)"; cat out/test-bpy52.log; \
	wait $$p45 || rc=1; \
	echo "== Blender 4.5 LTS: bpy 4.5.17, Python 3.11 ($(VENV45), out/test-bpy45.log)"; cat out/test-bpy45.log; \
	exit $$rc

demo: venv
	$(PY) tools/batch_bake.py --demo --output out/demo.blend

# Validates the manifest, downloads missing wheels into $(WHEELS) (pip download, kept for
# later builds), stages the tree with the wheels listed in its manifest and builds
# $(DIST)/path_motion_matching-<version>-<platform>.zip with `build --split-platforms`.
# Only the current platform: make package PLATFORMS=linux-x64
package: venv
	$(PY) tools/package.py --dist $(DIST) --wheels $(WHEELS) --platforms $(PLATFORMS)

# The committed manifest alone (no wheels listed; validates offline in a fresh clone).
validate: venv
	$(BLENDER_EXT) validate . $(VALID_TAGS)

# Only download (or reuse) the wheels, e.g. to fill a CI cache.
wheels: venv
	$(PY) tools/package.py --download-only --wheels $(WHEELS) --platforms $(PLATFORMS)

bench: venv
	$(PY) benchmarks/run_all.py --output out/bench
	$(PY) benchmarks/bench_retarget.py --output out/bench
	$(PY) benchmarks/bench_real_assets.py --output out/bench

clean:
	rm -rf dist out .pytest_cache
