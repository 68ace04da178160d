# Every target bootstraps .venv from nothing, so a fresh clone needs only python3.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test demo bench clean

$(STAMP): pyproject.toml avoid/detectors/_safa_kernel.c
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest

demo: $(STAMP)
	$(BIN)/avoid sim dataset --scene aisle --frames 100 --seed 1 --out demo/aisle
	$(BIN)/avoid roc --dataset demo/aisle --detector safa:D=15,train=10,guard=5 \
	    --detector os:k=0.7,train=10,guard=5 --detector cha:m=0.4,train=10,guard=5 \
	    --json demo/aisle-roc.json --plot demo/aisle-roc.png

bench: $(STAMP)
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) demo
