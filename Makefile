# Two commands for a fresh machine with python3 (>= 3.11) and make:
#   make reproduce   set up .venv on first use, install zspuffin, run the main job
#   make test        same set-up, then the test suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
OUT ?= out

.PHONY: reproduce test bench clean firmware-host firmware-header firmware-replay

$(STAMP): pyproject.toml
	$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "zspuffin needs Python >= 3.11")'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

reproduce: $(STAMP)
	$(BIN)/zspuffin reproduce --out $(OUT)

# one pytest worker per core; a file's tests stay together (they share compiled functions)
test: $(STAMP)
	$(BIN)/python -m pytest -n auto --dist loadfile

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_passive.py
	$(BIN)/python benchmarks/bench_full.py

# Firmware core on the host (docs/firmware.md); the tests build their own copy.
CC ?= cc
FW_CFLAGS := -std=c99 -Wall -Wextra -Werror -O2 -ffp-contract=off
FW_CORE := firmware/core
HEADER_DIR ?= firmware/esp32/main

firmware-host:
	mkdir -p build
	$(CC) $(FW_CFLAGS) -shared -fPIC -o build/libzsp_core.so $(FW_CORE)/*.c -lm

firmware-header: $(STAMP)
	$(BIN)/zspuffin export-firmware --out firmware/esp32/main

firmware-replay:
	mkdir -p build
	$(CC) $(FW_CFLAGS) -I$(FW_CORE) -I$(HEADER_DIR) -o build/zsp_replay firmware/host/zsp_replay.c $(FW_CORE)/*.c -lm

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
