# pfctl: the two commands a new user types are `make demo` and `make test`;
# while editing, `make test-fast` (skips tests marked slow) and `make lint`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
CONFIG ?= configs/paper_circle.yaml
RUN    ?= results/paper_circle

# mypy runs on the numerical core (non-strict, settings in pyproject.toml); a module of
# this list that does not exist yet is skipped.
MYPY_CORE := $(wildcard pfctl/spec.py pfctl/spectypes.py pfctl/simspec.py pfctl/ranges.py \
	pfctl/build.py pfctl/vessel.py pfctl/paths.py pfctl/guidance.py pfctl/control.py \
	pfctl/current.py pfctl/design pfctl/verify pfctl/envelope pfctl/gnc.py \
	pfctl/closedloop.py pfctl/kernel.py pfctl/ode.py pfctl/trajectory.py)

.PHONY: install bytecode demo test test-fast lint bench sweep fuzz clean

install: $(STAMP) bytecode

# pfctl's own bytecode, as a wheel install has it: an editable install has none, and where
# PYTHONDONTWRITEBYTECODE is set every command would compile pfctl's modules again
# (~70 ms of each `pfctl simulate`, issue 16). Cheap when up to date.
bytecode: $(STAMP)
	$(BIN)/python -m compileall -q pfctl

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(BIN)/python -c "from pfctl import ode_jit; ode_jit.warm()"  # numba's disk cache
	touch $(STAMP)

demo: install
	$(BIN)/pfctl design $(CONFIG) --out $(RUN)
	$(BIN)/pfctl simulate $(RUN)
	$(BIN)/pfctl verify $(RUN)

test: install
	MPLBACKEND=Agg $(BIN)/python -m pytest tests

test-fast: install
	MPLBACKEND=Agg $(BIN)/python -m pytest tests -m "not slow"

lint: install
	$(BIN)/ruff check pfctl tests
	$(BIN)/mypy $(MYPY_CORE)

# Long property-test run over the whole spec space (issue 17): many drawn specs loaded,
# and a few hundred designed, simulated and verified end to end.
fuzz: install
	PFCTL_FUZZ_EXAMPLES=5000 PFCTL_FUZZ_RUNS=200 MPLBACKEND=Agg $(BIN)/python -m pytest \
		tests/test_fuzz.py -q -s

bench: install
	MPLBACKEND=Agg $(BIN)/python -m pfctl.bench

sweep: install
	$(BIN)/pfctl sweep configs/sweep_small.yaml
	$(BIN)/pfctl sweep configs/sweep_mc.yaml

clean:
	rm -rf $(VENV) results/*/ .pytest_cache
