# demspec: `make install` on a fresh Debian machine, then `make test`.
VENV    ?= .venv
PY      := $(VENV)/bin/python
DEMSPEC := $(VENV)/bin/demspec
SUDO    := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: help install install-system install-python test test-fast specimen-tiny specimen-mono specimen-poly submit-mono submit-poly bench convergence reproduce clean
PROFILE ?= decks/cluster-local.toml

# `make` alone lists the targets (it installs nothing)
help:
	@echo "make install        apt-get liggghts, openmpi, slurm, munge; .venv with the pinned Python packages"
	@echo "make test           the test suite (real LIGGGHTS, LAMMPS and a one-node Slurm on tiny decks; minutes)"
	@echo "make test-fast      the tests that start no engine and no Slurm and are not marked slow (under a minute)"
	@echo "make specimen-tiny  decks/tiny.toml, every stage, a few seconds (TINY_DIR=runs/tiny; RANKS=N: engine.ranks)"
	@echo "make specimen-mono  the paper's monosized specimen;  make specimen-poly: the polydisperse one"
	@echo "                    (SPEED=fast: the verified fast preset, about a minute on 2 cores; default: paper rates)"
	@echo "make submit-mono    the same as chained Slurm jobs (PROFILE=$(PROFILE)); also submit-poly"
	@echo "make bench          the benchmark scripts in bench/"
	@echo "make convergence    the speed convergence study, both specimens (bench/studies/convergence.py; hours)"
	@echo "make reproduce      the paper-reproduction study, both specimens (bench/studies/reproduce.py; hours)"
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

# the whole suite (tests/fast, tests/engine, tests/slurm), one worker per core when pytest-xdist is installed, each
# test file on one worker (--dist loadfile: a file's module fixtures run once); test-fast: the tests marked neither
# engine, slurm nor slow (PYTEST_WORKERS= runs either in one process)
test:
	$(VENV)/bin/pytest -q $(PYTEST_WORKERS) --dist loadfile

PYTEST_WORKERS = $(shell $(PY) -c "import xdist" 2>/dev/null && echo "-n auto")
test-fast:
	$(VENV)/bin/pytest -q -m "not engine and not slurm and not slow" $(PYTEST_WORKERS)

TINY_DIR ?= runs/tiny
# RANKS=N: engine.ranks for the specimen targets (e.g. make specimen-poly RANKS=2); empty: the deck's own
RANKS ?=
RANKS_SET = $(if $(strip $(RANKS)),--set engine.ranks=$(strip $(RANKS)))

specimen-tiny:
	$(DEMSPEC) run decks/tiny.toml -o $(TINY_DIR) --force $(RANKS_SET)

# SPEED=fast: the verified fast preset (docs/speed.md); the decks' default is the paper's rates
SPEED ?= paper
specimen-mono:
	$(DEMSPEC) info decks/mono.toml --rate --set speed.preset=$(SPEED) $(RANKS_SET)
	$(DEMSPEC) run decks/mono.toml --set speed.preset=$(SPEED) $(RANKS_SET)

specimen-poly:
	$(DEMSPEC) info decks/poly.toml --rate --set speed.preset=$(SPEED) $(RANKS_SET)
	$(DEMSPEC) run decks/poly.toml --set speed.preset=$(SPEED) $(RANKS_SET)

submit-mono:
	$(DEMSPEC) submit decks/mono.toml --profile $(PROFILE)

submit-poly:
	$(DEMSPEC) submit decks/poly.toml --profile $(PROFILE)

# every ratio of docs/speed.md in one run (ratios: the load of a shared machine cancels); the RATIO lines last.
# BENCH_RUN: a poly run whose compaction, fragmentation and stabilisation are done (made here if missing).
BENCH_RUN ?= bench/out/poly-fast
bench:
	mkdir -p bench/out
	$(DEMSPEC) run decks/poly.toml --set speed.preset=fast -o $(BENCH_RUN) --stages compaction,fragmentation,stabilisation --no-progress --no-post
	$(PY) -m bench.bench_mpi $(BENCH_RUN) | tee bench/out/bench.log
	$(PY) -m bench.bench_dense_overhead $(BENCH_RUN) | tee -a bench/out/bench.log
	$(PY) -m bench.bench_deck_overhead decks/poly.toml | tee -a bench/out/bench.log
	$(PY) -m bench.bench_packing | tee -a bench/out/bench.log
	$(PY) -m bench.bench_dump_reader | tee -a bench/out/bench.log
	@echo "---- ratios"; grep -h '^RATIO' bench/out/bench.log

# the long studies (resumable: a rerun runs only what is missing); tables in OUT/*.md, see docs/speed.md and
# docs/reproduction.md
CONVERGENCE_OUT ?= bench/out/convergence
REPRODUCE_OUT ?= bench/out/reproduce
convergence:
	$(PY) -m bench.studies.convergence --out $(CONVERGENCE_OUT)

reproduce:
	$(PY) -m bench.studies.reproduce --out $(REPRODUCE_OUT)

# every run the targets above made lives in runs/; a single run directory: demspec clean RUN_DIR [--dry-run]
clean:
	rm -rf runs bench/out .pytest_cache build *.egg-info
