# One virtual environment in .venv/ holds everything the tests, the demo and the benchmarks need.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
EXTRAS ?= train,sim,ray,dev

.PHONY: install test bench lint demo clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[$(EXTRAS)]"
	touch $(STAMP)

test: install
	$(BIN)/python -m pytest -q

bench: install
	$(BIN)/python -m vla0_data.bench --out build/bench.md

lint: install
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

demo: install
	$(BIN)/vla0-data inspect examples/data/so100/episode_0
	$(BIN)/vla0-data convert examples/data/so100/episode_0 examples/data/so100/episode_1 \
		--pipeline pipelines/so100_ros2.toml --val-fraction 0.5 --out build/demo/shards
	$(BIN)/vla0-data stats examples/data/so100/episode_0 examples/data/so100/episode_1 \
		--pipeline pipelines/so100_ros2.toml --val-fraction 0.5 --out build/demo/stats.json

clean:
	rm -rf build .pytest_cache .hypothesis
