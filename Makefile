# NICO-EMIL-sim: every target sets up the local virtual environment (.venv) from
# pyproject.toml the first time, so on a fresh machine `make collect` and `make test`
# are all a user types.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
# pytest-xdist processes for `make test` (see the test target)
TEST_WORKERS ?= 2

.PHONY: collect collect-small train train-quick figures lint test test-heavy bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --retries 10 --upgrade pip
	@# a registry download cut short is retried whole, up to three times
	@for try in 1 2 3; do \
	  $(VENV)/bin/pip install --quiet --retries 10 --resume-retries 20 -e '.[dev]' && exit 0; \
	  echo "make: pip install failed (try $$try of 3)" >&2; sleep 10; \
	done; exit 1
	touch $(STAMP)

collect: $(STAMP)
	$(PY) -m collect run --out corpus

collect-small: $(STAMP)
	$(PY) -m collect run --out corpus-small --preset small
	$(PY) -m collect verify corpus-small
	$(PY) -m collect info corpus-small

train: $(STAMP)
	$(PY) -m model train --corpus corpus --model amtrnn --modalities au,sm,vi --splits 10 --out runs/amtrnn
	$(PY) -m model figures runs/amtrnn

train-quick: $(STAMP)
	$(PY) -m model synth --out corpus-quick --samples 40 --max-len 120
	$(PY) -m model train --corpus corpus-quick --splits 2 --epochs 30 --out runs/quick --no-progress
	$(PY) -m model figures runs/quick

lint: $(STAMP)
	$(VENV)/bin/ruff check .

# the tests in TEST_WORKERS processes (a test file in one), then the Ray ones on their own
test: $(STAMP)
	@$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m "not heavy and not ray"; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests: failing"; exit 1; fi; \
	[ $$rc -eq 0 ] || exit $$rc; \
	$(PY) -m pytest -q -m "ray and not heavy"; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no Ray tests: failing"; exit 1; fi; exit $$rc

test-heavy: $(STAMP)
	$(PY) -m pytest -q -m heavy

bench: $(STAMP)
	$(PY) bench/bench_physics.py
	$(PY) bench/bench_render.py
	$(PY) bench/bench_audio.py
	$(PY) bench/bench_model.py
	$(PY) bench/bench_collect.py --samples 1

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
