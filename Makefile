# pneumatic_suspension_ros: the commands of the README.
#   make run    set up (first time: venv + colcon build), then run the default suite
#   make test   set up, then lint (ruff) and the test suite (pytest)
# Everything runs inside .venv with the colcon install sourced (scripts/env.sh).

SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help

ENV := . scripts/env.sh
# Extra pytest arguments, e.g. make test PYTEST_ARGS='-k plant -x'
PYTEST_ARGS ?=
# Arguments for scripts/run_suite.sh (none: the default scenario)
RUN_ARGS ?=

.PHONY: help setup run test test-realtime test-slow lint bench clean distclean

help:
	@echo 'make setup      create .venv (requirements.txt) and colcon-build install/ (idempotent, fast)'
	@echo 'make run        setup, then scripts/run_suite.sh (default scenario)'
	@echo 'make test       setup, then ruff check and pytest test/ (behaviour only: no realtime, no slow tests)'
	@echo 'make test-realtime  setup, then the tests marked realtime (timing of this machine: run it quiet)'
	@echo 'make test-slow  setup, then the tests marked slow (the full-length Radau runs, minutes)'
	@echo 'make lint       ruff check only'
	@echo 'make bench      setup, then every benchmark: python -m benchmarks (soak: SOAK_MINUTES=10 for the full 10 min)'
	@echo 'make clean      remove build/ install/ log/ and caches (keeps .venv)'
	@echo 'make distclean  clean, and remove .venv too'

setup:
	bash scripts/setup_env.sh

run: setup
	$(ENV) && bash scripts/run_suite.sh $(RUN_ARGS)

# Lint and tests both run; the target fails if either failed. pytest's exit
# code 5 (no tests collected) is a failure too.
# make test also installs the C tools the ECU tests need (scripts/setup_env.sh)
test: export PSR_TEST_TOOLS := 1
test: setup
	@$(ENV); \
	lint_rc=0; ruff check . || lint_rc=$$?; \
	test_rc=0; python -m pytest test/ $(PYTEST_ARGS) || test_rc=$$?; \
	if [ $$test_rc -eq 5 ]; then echo 'make test: pytest collected no tests' >&2; test_rc=1; fi; \
	if [ $$lint_rc -ne 0 ]; then echo "make test: ruff check failed ($$lint_rc)" >&2; fi; \
	if [ $$test_rc -ne 0 ]; then echo "make test: pytest failed ($$test_rc)" >&2; fi; \
	[ $$lint_rc -eq 0 ] && [ $$test_rc -eq 0 ]

# The tests the default run deselects (setup.cfg addopts), by marker; no
# test collected (exit 5) is a failure here too.
test-realtime test-slow: setup
	@$(ENV); \
	test_rc=0; python -m pytest test/ -m $(@:test-%=%) $(PYTEST_ARGS) || test_rc=$$?; \
	if [ $$test_rc -eq 5 ]; then echo 'make $@: pytest collected no tests' >&2; test_rc=1; fi; \
	if [ $$test_rc -ne 0 ]; then echo "make $@: pytest failed ($$test_rc)" >&2; fi; \
	[ $$test_rc -eq 0 ]

lint:
	@if [ ! -x .venv/bin/ruff ]; then bash scripts/setup_env.sh; fi
	.venv/bin/ruff check .

# One benchmark: make bench BENCH=suite (names: python -m benchmarks --help)
BENCH ?=
bench: setup
	$(ENV) && python -m benchmarks --soak-minutes $${SOAK_MINUTES:-1} $(BENCH)

clean:
	rm -rf build install log .pytest_cache .ruff_cache .setup_env.lock
	find . -path ./.venv -prune -o -type d -name __pycache__ -prune -exec rm -rf {} +

distclean: clean
	rm -rf .venv
