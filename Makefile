# demspec: `make install` on a fresh Debian machine, then `make test`.
VENV    ?= .venv
PY      := $(VENV)/bin/python
DEMSPEC := $(VENV)/bin/demspec
SUDO    := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: install install-system install-python test specimen-tiny specimen-mono specimen-poly submit-mono submit-poly bench clean
PROFILE ?= decks/cluster-local.toml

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

clean:
	rm -rf runs bench/out .pytest_cache
