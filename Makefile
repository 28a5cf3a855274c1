# pfctl: the two commands a new user types are `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
CONFIG ?= configs/paper_circle.yaml
RUN    ?= results/paper_circle

.PHONY: install demo test bench sweep clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: install
	$(BIN)/pfctl design $(CONFIG) --out $(RUN)
	$(BIN)/pfctl simulate $(RUN)
	$(BIN)/pfctl verify $(RUN)

test: install
	MPLBACKEND=Agg $(BIN)/python -m pytest tests

bench: install
	MPLBACKEND=Agg $(BIN)/python -m pfctl.bench

sweep: install
	$(BIN)/pfctl sweep configs/sweep_small.yaml
	$(BIN)/pfctl sweep configs/sweep_mc.yaml

clean:
	rm -rf $(VENV) results/*/ .pytest_cache
