# Two commands on a fresh machine with Python 3.11 and make:
#   make demo   – set up, then run the twin demo (writes runs/<timestamp>/)
#   make test   – set up, then run the whole test suite
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test setup bench clean lock lint firmware avr-toolchain

setup: $(STAMP) firmware

# A new top-level package needs the editable install redone, hence the __init__ files.
$(STAMP): requirements.lock pyproject.toml $(wildcard */__init__.py)
	@command -v $(PYTHON) >/dev/null || { echo "make: $(PYTHON) not found; install Python 3.11 or run 'make PYTHON=/path/to/python3.11'"; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock
	$(PY) -m pip install --quiet --no-deps -e .
	@touch $(STAMP)

# The Kilobot program in firmware/: the host library the twin's firmware robots
# run, and (with avr-gcc) an AVR object file against kilolib's API as a check.
firmware: $(STAMP) avr-toolchain
	@$(PY) -m sim.firmware_build

# gcc-avr for the firmware's AVR check: installed when missing and make runs as
# root with apt-get (about half a minute); otherwise the check is skipped.
avr-toolchain:
	@command -v avr-gcc >/dev/null || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "make: installing gcc-avr and avr-libc for the firmware's AVR check"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
	      gcc-avr avr-libc binutils-avr >/dev/null) || echo "make: gcc-avr not installed; the AVR check is skipped"; \
	  else echo "make: avr-gcc not found (apt-get install gcc-avr avr-libc); the firmware's AVR check is skipped"; fi; }

demo: setup
	$(VENV)/bin/kbarena demo

# The console's browser tests drive Debian's Chromium through chromedriver.
CHROMEDRIVER := /usr/bin/chromedriver
$(CHROMEDRIVER):
	@if command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
	  echo "make: installing chromium and chromium-driver for the console's browser tests"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null; \
	else echo "make: the console tests need Debian's chromium and chromium-driver: sudo apt-get install chromium chromium-driver"; exit 2; fi

test: setup $(CHROMEDRIVER)
	$(VENV)/bin/pytest -q

# The rule set is [tool.ruff] in pyproject.toml.
lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	@for b in twin tracker calibration light policy; do $(VENV)/bin/kbarena bench $$b || exit 1; done

# Refresh the pinned versions from the current environment.
lock:
	$(PY) -m pip freeze --exclude-editable | grep -v '^kilobot-arena' > requirements.lock

clean:
	rm -rf $(VENV) runs .pytest_cache sim/firmware_host/build
