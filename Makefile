# demspec: `make install` on a fresh Debian machine, then `make test`.
VENV    ?= .venv
PY      := $(VENV)/bin/python
DEMSPEC := $(VENV)/bin/demspec
SUDO    := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: help install install-system install-python test specimen-tiny specimen-mono specimen-poly submit-mono submit-poly bench clean
PROFILE ?= decks/cluster-local.toml

# `make` alone lists the targets (it installs nothing)
help:
	@echo "make install        apt-get liggghts, openmpi, slurm, munge; .venv with the pinned Python packages"
	@echo "make test           the test suite (real LIGGGHTS, LAMMPS and a one-node Slurm on tiny decks; minutes)"
	@echo "make specimen-tiny  decks/tiny.toml, every stage, a few seconds (TINY_DIR=runs/tiny)"
	@echo "make specimen-mono  the paper's monosized specimen;  make specimen-poly: the polydisperse one"
	@echo "make submit-mono    the same as chained Slurm jobs (PROFILE=$(PROFILE)); also submit-poly"
	@echo "make bench          the benchmark scripts in bench/"
	@echo "make clean          delete runs/, bench/out/, .pytest_cache and build leftovers (build/, *.egg-info)"

install: install-system install-python

install-system:
	$(SUDO) apt-get update
	$(SUDO) DEBIAN_FRONTEND=noninteractive apt-get install -y liggghts liggghts-doc openmpi-bin coreutils
	$(SUDO) DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends slurm-wlm slurmctld slurmd slurm-client munge

install-python:
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install --upgrade pip
	$(VENV)/bin/pip install -e '.[test,lammps]'

test:
	$(VENV)/bin/pytest -q

TINY_DIR ?= runs/tiny

specimen-tiny:
	$(DEMSPEC) run decks/tiny.toml -o $(TINY_DIR) --force

specimen-mono:
	$(DEMSPEC) info decks/mono.toml --rate
	$(DEMSPEC) run decks/mono.toml

specimen-poly:
	$(DEMSPEC) info decks/poly.toml --rate
	$(DEMSPEC) run decks/poly.toml

submit-mono:
	$(DEMSPEC) submit decks/mono.toml --profile $(PROFILE)

submit-poly:
	$(DEMSPEC) submit decks/poly.toml --profile $(PROFILE)

bench:
	$(PY) bench/bench_packing.py
	$(PY) bench/bench_dump_reader.py

# every run the targets above made lives in runs/; a single run directory: demspec clean RUN_DIR [--dry-run]
clean:
	rm -rf runs bench/out .pytest_cache build *.egg-info
