# clcot-kit: `make reproduce` runs the main job, `make test` runs every check CI runs.
# Each target creates .venv and installs environment.txt + the package on first use.

PRESET ?= small
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# One BLAS/OpenMP thread: on a 2-core machine, torch's and numpy's thread pools fighting another
# process made training steps 10x slower (NOTES.md). Offline: nothing may be downloaded at run time.
export OMP_NUM_THREADS := 1
export HF_HUB_OFFLINE := 1
export PYTHONHASHSEED := 0

.PHONY: reproduce test lint bench lab clean faults

# --no-cache-dir: pip's cache would hold a second copy of every wheel; CI once ran out of disk
# while installing.
$(STAMP): environment.txt pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-cache-dir -r environment.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-cache-dir --no-deps \
		--no-build-isolation -e .
	touch $(STAMP)

reproduce: $(STAMP)
	$(PY) -m clcot_kit reproduce --preset $(PRESET)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: lint
	$(PY) -m pytest tests -q
	CLCOT_PRESET=tiny $(PY) -m pytest --nbval-lax notebooks/ -q

# The whole fault campaign (tests/faults.py): 100 kill points, the training stages' included, each
# run a fresh `python -m clcot_kit`; `make test` runs 22 (tests/test_faults.py says which).
faults: $(STAMP)
	$(PY) tests/faults.py --points 100

bench: $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check -r benchmarks/requirements.txt
	$(PY) benchmarks/sim_throughput.py
	$(PY) benchmarks/demo_throughput.py
	$(PY) benchmarks/annotate_throughput.py
	$(PY) benchmarks/perception_gap.py
	$(PY) benchmarks/prior_worth.py
	$(PY) benchmarks/training_speed.py
	$(PY) benchmarks/learnability.py
	$(PY) benchmarks/handwritten.py
	$(PY) benchmarks/reactive_teacher.py
	$(PY) benchmarks/reactive_dagger.py
	$(PY) benchmarks/policy_closed_loop.py
	$(PY) benchmarks/chain_parse.py

lab: $(STAMP)
	$(VENV)/bin/jupyter lab notebooks/

clean:
	rm -rf $(VENV) runs
