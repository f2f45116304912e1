# The two commands of the README: `make run` and `make test`. Both create the environment
# (.venv, pinned wheels, generated mwcv_msgs interfaces) when it is missing.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
MWCV := $(VENV)/bin/mwcv
ENV_STAMP := $(VENV)/.mwcv-env-stamp
# extra arguments: make run ARGS="--rate 5", make test PYTEST_ARGS="-k plant"
ARGS ?=
PYTEST_ARGS ?=
# pytest workers: 3 on the 2-core machine (issue 18; docs/testing.md, "Longest first, three
# workers"): at -n 2 the suite kept about one core busy (its integration tests wait for sim
# time at 1x); -n 3 ran it in 540 s with 10.8 CPU-min, every test passing (load 3-7); -n 4 is
# not shown safe (5 failures at load 6-18, as many as -n 2 at 6-20: 4 graphs at 1x beside
# CPU-bound unit tests on 2 cores is the risk for the controller graphs). Reverted once (two
# fresh clones failed test_faults' NaN test: a fusion silent for 60 s, cause not found, not the
# kill test's shm clean: docs/testing.md, "The -n 3 failure of session 9"), re-applied with a
# readiness timeout that names the stuck phase and the node's stack (launch/hang.py)
JOBS ?= 3

.PHONY: env msgs run test bench clean distclean

env: $(ENV_STAMP) msgs

$(ENV_STAMP): pyproject.toml tools/bootstrap.sh
	@VENV=$(VENV) tools/bootstrap.sh
	@touch $@

# no-op when the installed interfaces match the .msg files (hash stamp)
msgs: $(ENV_STAMP)
	@$(PY) -m mwcv_msgs_py.build_interfaces

run: env
	$(MWCV) up $(ARGS)

# pytest exit 5 (no test collected) is a failure here, like any other non-zero exit.
test: env
	@set +e; OPENBLAS_NUM_THREADS=$${OPENBLAS_NUM_THREADS:-1} $(PY) -m pytest -n $(JOBS) $(PYTEST_ARGS); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "error: pytest collected no tests" >&2; exit 1; fi; exit $$rc

bench: env
	$(MWCV) bench --out bench/report.json --doc docs/benchmarks.md

clean:
	rm -rf build .pytest_cache runs
distclean: clean
	rm -rf $(VENV)
