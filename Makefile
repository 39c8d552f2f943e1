# Two commands set up a fresh machine: `make demo` and `make test`.
# Both create .venv from PyPI when it is missing (Python 3.12 preferred, 3.11 accepted).

VENV      := .venv
PY        := $(VENV)/bin/python
STAMP     := $(VENV)/.installed
# DDS stays on loopback and in a domain of its own (see design.md, "Running ROS").
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_DOMAIN_ID ?= 42
# The venv prefix is an ament prefix: message packages live under $(VENV)/share.
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
export MPLBACKEND := Agg
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: venv demo test bench soak clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py package.xml
	@test -x $(PY) || bash tools/make_venv.sh $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt
	$(PY) -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e . --config-settings editable_mode=compat
	@touch $@

demo: $(STAMP)
	$(PY) -m orientation_planner.demo

test: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

# Benchmarks (bench/README.md): peers installed one by one with numpy/scipy held; a peer that
# fails to install is reported unavailable by the harness. BENCH_ARGS=--quick: under 2 minutes.
BENCH_STAMP := $(VENV)/.bench-installed

$(BENCH_STAMP): $(STAMP) requirements-bench.txt
	$(PY) -m pip freeze --disable-pip-version-check | grep -iE '^(numpy|scipy)==' > $(VENV)/bench-constraints.txt
	@failed=; for req in $$(sed 's/#.*//' requirements-bench.txt); do \
	    $(PY) -m pip install --disable-pip-version-check -q -c $(VENV)/bench-constraints.txt "$$req" \
	        || failed="$$failed $$req"; \
	done; \
	if [ -n "$$failed" ]; then echo "bench: could not install$$failed; the harness reports it as unavailable"; \
	else touch $@; fi

bench: $(BENCH_STAMP)
	$(PY) -m bench.run $(BENCH_ARGS)

# The long reliability runs (10 min soak at 1 kHz, load, rate scan): bench/results/soak.*.
soak: $(STAMP)
	$(PY) -m bench.soak $(SOAK_ARGS)

clean:
	rm -rf $(VENV) build install log .pytest_cache demo_output
