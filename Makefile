# Two commands set everything up: `make run` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= results/paper
# The finished paper run's report, figures (PNG) and manifest are committed here (not the Parquet files).
PUBLISH ?= docs/results/paper

.PHONY: run test quick bench lint clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip uv -c constraints.txt
	# torch is pinned explicitly: an unpinned torch pulls a multi-GB CUDA build.
	$(BIN)/python -m pip install -q torch==2.13.0 -c constraints.txt
	# uv installs the rest, the same pinned versions, ~5x faster than pip (docs/benchmarks.md); pip if uv cannot
	$(BIN)/uv pip install -q --python $(BIN)/python -e '.[all,dev]' -c constraints.txt \
	  || $(BIN)/python -m pip install -q -e '.[all,dev]' -c constraints.txt
	touch $(STAMP)

# The paper's whole evaluation into $(OUT) (resumable: rerun to continue), then published into $(PUBLISH).
run: $(STAMP)
	$(BIN)/swarmwall reproduce --out $(OUT) --executor local --publish $(PUBLISH)

quick: $(STAMP)
	$(BIN)/swarmwall reproduce --out results/quick --quick

test: $(STAMP)
	$(BIN)/ruff check .
	# one worker per core, a test file per worker at a time (module fixtures such as the Ray instance start once)
	$(BIN)/python -m pytest -q -n auto --dist loadfile

bench: $(STAMP)
	$(BIN)/swarmwall bench

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) results .pytest_cache .ruff_cache
