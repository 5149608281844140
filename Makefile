# The README's two commands: `make pilot` (the main job) and `make test` (every test).
# Both create the virtual environment on first use.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch's CPU build, pinned: an unpinned torch pulls a multi-GB CUDA build.
	$(PY) -m pip install -q 'torch==2.13.0'
	$(PY) -m pip install -q -e '.[dev,yolo,scale,calibrate]'
	touch $(STAMP)

.PHONY: pilot demo test lint bench
# The paper's protocol with 18 simulated participants on every core, then the analysis report. POPULATION is
# who they are (protocols/populations/: hand-set.toml, the population before any calibration; the fitted one
# is written by vosa-study calibrate, docs/calibration.md); `make pilot POPULATION=...` runs another.
POPULATION ?= protocols/populations/paper.toml
# WORLD is the simulated world's settings preset (study/worlds/sim_settings.py): FAST, the world the paper's
# population was fitted in, which gives its people's outcomes in distribution as FULL does (docs/pilot-findings.md,
# "Throughput and the world settings") at about 0.4 of the CPU. `vosa-study pilot`'s own default is FULL, because the
# hand-set people still get stuck in FAST more often: `make pilot POPULATION=protocols/populations/hand-set.toml
# WORLD=full` for them.
WORLD ?= fast
pilot: $(STAMP)
	$(VENV)/bin/vosa-study pilot --participants 18 --protocol protocols/paper.toml --population $(POPULATION) \
		--world-settings $(WORLD)

demo: $(STAMP)
	$(VENV)/bin/vosa-study demo

# The lint and the type checker first: they take seconds and name the line, the suite takes minutes.
test: lint
	$(PY) -m pytest -n 2 -q

# ruff, then mypy on study, vosa and analysis (strict; settings in pyproject.toml, cache in .mypy_cache).
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(PY) $$b || exit 1; done
