# One-command entry points; each creates the virtual environment it needs.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv test test-slow test-portable demo bench fmu clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# pytest-xdist workers of the default suite (XDIST= runs it in one process): most of its
# tests keep one core busy (a simulation, or a child process waited for), so two workers
# use both cores of a 2-core machine; the slow studies run in one process (SLOW_XDIST),
# since some of them time a run against another
XDIST ?= -n 2 --dist loadgroup
SLOW_XDIST ?=
# the suites start a hundred and more Python processes (commands, FMU workers, Dask
# workers): each reads the project's bytecode from __pycache__ instead of compiling its
# sources again, also where the environment sets PYTHONDONTWRITEBYTECODE
TEST_ENV := TI_SKIP_VERSION_CHECK=ON PYTHONDONTWRITEBYTECODE=

## the default test suite (minutes on 2 cores)
test: $(STAMP)
	$(TEST_ENV) $(BIN)/python -m pytest -q $(XDIST)

## long studies marked slow
test-slow: $(STAMP)
	$(TEST_ENV) $(BIN)/python -m pytest -q $(SLOW_XDIST) -m slow

## the default suite again in a second arithmetic on this machine: the kernels with
## Taichi's fast math (FMA contraction, reassociation) and OpenBLAS on its Sandy Bridge
## kernel (AVX without FMA); what another CPU's rounding would change
test-portable: $(STAMP)
	PSE_FAST_MATH=1 OPENBLAS_CORETYPE=SandyBridge $(TEST_ENV) $(BIN)/python -m pytest -q $(XDIST)

## the main job: case C, full transfer, CSV + NPZ + plots in results/C
## (DEMO_ARGS: more options of pse run, e.g. DEMO_ARGS='--t-end 2000' for a short one)
DEMO_ARGS ?=
demo: $(STAMP)
	mkdir -p results/C
	TI_SKIP_VERSION_CHECK=ON $(BIN)/pse run C $(DEMO_ARGS) --out results/C/C.csv --out results/C/C.npz --plot results/C

## benchmark suite (benchmarks/README.md): tables + benchmarks/results/*.json;
## BENCH_ARGS=--quick for the fast variant (a few minutes)
bench: $(STAMP)
	TI_SKIP_VERSION_CHECK=ON $(BIN)/python benchmarks/bench.py $(BENCH_ARGS)

## PSE.fmu (FMI 2.0 co-simulation) from preset C; see docs/fmu.md
fmu: $(STAMP)
	TI_SKIP_VERSION_CHECK=ON $(BIN)/pse fmu build C -o PSE.fmu

clean:
	rm -rf $(VENV) results .pytest_cache
