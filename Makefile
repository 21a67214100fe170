# Two commands for a newcomer: `make reproduce` and `make test`.
# Both create .venv (if missing) and install the project into it first.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
OUT ?= results

# Python's bytecode cache, whatever the environment says: with PYTHONDONTWRITEBYTECODE set (as on
# this machine) every process would compile the project's modules, and pytest rewrite
# the tests, again. The cache lives in __pycache__ folders, which git ignores.
unexport PYTHONDONTWRITEBYTECODE

.PHONY: test test-long lint reproduce studies panda-study rigid-table-study bench install clean chromium notebook notebook-run diagram warm

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

test: $(STAMP) chromium warm lint
	$(PY) -m pytest -q

# The long studies (pytest's "long" marker): larger copies of claims make test checks at a
# smaller scale, each too long for the suite's 4-minute budget.
test-long: $(STAMP) warm
	$(PY) -m pytest -q -m long

# The lint gate (ruff, its rule set in pyproject.toml's [tool.ruff]): part of make test, so of CI.
lint: $(STAMP)
	$(VENV)/bin/ruff check --no-cache .

# The numba kernels compiled once into their cache before many processes need them.
warm: $(STAMP)
	$(PY) -m bounded_force.app.batch.warm

# Debian's chromium for the headless-browser check of the Meshcat HTML, and graphviz for
# the notebook's diagram drawing; each check is skipped (with a message) where it cannot
# be installed.
chromium:
	@{ command -v chromium >/dev/null 2>&1 && command -v dot >/dev/null 2>&1; } || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing Debian's chromium and graphviz for the browser and drawing checks"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium graphviz) >/dev/null 2>&1 \
	      || echo "note: could not install chromium / graphviz; those checks will be skipped"; \
	  else echo "note: chromium or graphviz missing and not root; those checks will be skipped"; fi; }

# JupyterLab into .venv, then the notebook.
notebook: $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check jupyterlab
	$(VENV)/bin/jupyter lab notebooks/paper_experiment.ipynb

# The notebook executed headless (no browser, no JupyterLab): a copy with its outputs in
# build/notebook/; the committed notebook stays without outputs.
notebook-run: $(STAMP) warm
	$(VENV)/bin/jupyter nbconvert --to notebook --execute notebooks/paper_experiment.ipynb \
	  --output-dir build/notebook --ExecutePreprocessor.timeout=600
	$(VENV)/bin/jupyter nbconvert --to notebook --execute notebooks/panda_force.ipynb \
	  --output-dir build/notebook --ExecutePreprocessor.timeout=600

# The notebook's closed-loop drawing for machines without graphviz (needs graphviz's dot).
diagram: $(STAMP)
	$(PY) -m bounded_force.app.reports.diagram_svg notebooks/closed_loop_diagram.svg

reproduce: $(STAMP) warm
	$(VENV)/bin/bounded-force reproduce --out $(OUT)

# The shipped studies (studies/*.yaml), each into studies_results/NAME; resumable.
STUDIES := $(basename $(notdir $(wildcard studies/*.yaml)))
studies: $(STAMP)
	@for s in $(STUDIES); do \
	  $(VENV)/bin/bounded-force sweep --study studies/$$s.yaml --out studies_results/$$s || exit $$?; \
	done

# The Panda users' question (docs/arms.md): every controller, 20 seeds, pad stiffness 2000-50000 N/m.
panda-study: $(STAMP) warm
	$(VENV)/bin/bounded-force compare --scenario scenarios/panda_table.yaml --seeds 20 \
	  --stiffness 2000,5000,10000,20000,50000 --out studies_results/panda_compare

# The rigid table (docs/arms.md, "The rigid table"): every controller over RIGID_SEEDS seeds and the
# tip's stiffness 1e4-1e6 N/m, for each friction mu and each force source (the F/T sensor at the
# flange, the Panda's joint-torque estimate; their noise docs/conditions.md's), then one table.
RIGID_SEEDS ?= 20
RIGID_MU ?= 0 0.3 0.5
RIGID_OUT ?= studies_results/rigid_table
rigid-table-study: $(STAMP) warm
	@set -e; folders=""; for mu in $(RIGID_MU); do for source in ft_sensor joint_torque; do \
	  out=$(RIGID_OUT)/mu$${mu}_$${source}; folders="$$folders $$out"; \
	  $(VENV)/bin/bounded-force compare --scenario scenarios/panda_rigid_table.yaml --seeds $(RIGID_SEEDS) \
	    --stiffness 10000,100000,1000000 --set plane.friction=$$mu --set force_source=$$source \
	    --set ft_sensor.kind=flange --set ft_sensor.force_std=0.05 --set ft_sensor.torque_std=0.0025 \
	    --set joint_torque_sensor.noise_std=0.05 --out $$out; \
	done; done; $(PY) -m bounded_force.app.reports.rigid_table_study $$folders

bench: $(STAMP)
	$(PY) benchmarks/run.py

clean:
	rm -rf $(VENV) results studies_results .pytest_cache
