# The kit's two entry points: `make demo` (the main job) and `make test` (all tests).
# Both create .venv from environment.txt when it is missing or older than the pins.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# nbgrader calls alembic through PATH, so the venv's bin goes first.
# TORCH_DEVICE_BACKEND_AUTOLOAD=0: torch skips its scan of every package for device back-ends, a quarter of
# its import time in each process (autograder/course/paths.py, TORCH_QUICK_IMPORT).
RUN := PATH="$(CURDIR)/$(BIN):$$PATH" MPLBACKEND=Agg TORCH_DEVICE_BACKEND_AUTOLOAD=0

.PHONY: demo system-deps sandbox-deps gradebook-deps browser-deps test test-fast test-slow test-catalogue bench bench-train bench-marks bench-dagger bench-grade bench-class bench-bundle bench-threads bench-gradescope bench-demo bench-test-cpu release solutions check-release student gradescope venv clean

venv: $(STAMP)

$(STAMP): environment.txt pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip>=24"
	$(BIN)/python -m pip install --quiet -r environment.txt
	# jupyter-events' jsonschema extra brings rfc3987-syntax, which builds a grammar each time jsonschema is
	# imported: about 2 s of CPU in every process that reads a notebook (each nbgrader command, each grading).
	# Without it jsonschema leaves only the "iri" format unchecked, which nothing here uses.
	$(BIN)/python -m pip uninstall --quiet --yes rfc3987-syntax
	touch $(STAMP)

demo: $(STAMP) sandbox-deps
	$(RUN) $(BIN)/python -m autograder.classroom
	$(RUN) $(BIN)/python -m flappy --method bc --env hard --notebook source/hw1/p1_behaviour_cloning.ipynb
	$(RUN) $(BIN)/python -m flappy --method bc_flow --env hard --notebook source/hw1/p2_flow_matching.ipynb
	$(RUN) $(BIN)/python -m flappy --method dagger --env hard --notebook source/hw1/p3_dagger.ipynb
	$(RUN) $(BIN)/python -m flappy --method bc --env tilt --notebook source/hw1/p1_behaviour_cloning.ipynb
	$(RUN) $(BIN)/python -m flappy --method dagger --env tilt --notebook source/hw1/p3_dagger.ipynb
	$(RUN) $(BIN)/python -m flappy.compare results/bc_hard.txt results/bc_flow_hard.txt results/dagger_hard.txt results/bc_tilt.txt results/dagger_tilt.txt

# Student notebooks from the instructor notebooks (nbgrader generate_assignment).
release: $(STAMP)
	$(RUN) $(BIN)/python -m autograder.course release

# The answer key: the instructor notebooks executed top to bottom, outputs kept.
solutions: $(STAMP)
	$(RUN) $(BIN)/python -m autograder.course solutions

# A term's student bundle in dist/: the flappy wheel and the archive students download.
student: $(STAMP)
	$(RUN) $(BIN)/python -m autograder.course.student_bundle --out dist

# The course's autograder for Gradescope in dist/: the grader, its checks and the library, no answer.
gradescope: $(STAMP)
	$(RUN) $(BIN)/python -m autograder.classroom.gradescope build --out dist

check-release: $(STAMP)
	$(RUN) $(BIN)/python -m autograder.course check

# Everything but the catalogue's long tail, in one pytest session: the layering contracts first, then the
# quick tests and the end-to-end ones side by side (tests/conftest.py orders them: each worker starts with
# its own long tests and ends with quick ones, and an idle worker takes tests queued for the other).
# One line a test (-v): a CI log that ends early still names the tests that ran and failed.
test: $(STAMP) system-deps
	$(RUN) $(BIN)/lint-imports
	$(RUN) $(PYTEST) -m "not catalogue" --dist worksteal -v --durations=12

# Two pytest workers, one torch thread each: the slow tests are many small trainings and
# grader processes, which share two cores better this way than one worker with two threads.
# make bench-test-cpu samples the same session (tests/test_bench_test_cpu.py holds the two together).
PYTEST := OMP_NUM_THREADS=1 $(BIN)/python -m pytest -n 2

# System tools beside Python: bubblewrap (the grader's sandbox) and PostgreSQL (the gradebook
# of parallel grading; its tests start a private server). Installed with apt-get where the
# command runs as root on Debian (as CI does); otherwise one line names the package.
system-deps: sandbox-deps gradebook-deps browser-deps

sandbox-deps:
	@command -v bwrap >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -qq && apt-get install -y -qq bubblewrap >/dev/null; \
	  else echo "the grader's sandbox needs bubblewrap: install the package 'bubblewrap' (e.g. sudo apt-get install bubblewrap)"; exit 1; fi; }

gradebook-deps:
	@{ command -v pg_ctl >/dev/null 2>&1 || ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1; } || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -qq && apt-get install -y -qq postgresql >/dev/null; \
	  else echo "parallel grading's gradebook needs PostgreSQL: install the package 'postgresql' (e.g. sudo apt-get install postgresql)"; exit 1; fi; }

# The browser tests' Chromium (tests/test_browser.py; playwright drives it and downloads no browser of its own).
browser-deps:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -qq && apt-get install -y -qq chromium >/dev/null; \
	  else echo "the browser tests need Chromium: install the package 'chromium' (e.g. sudo apt-get install chromium)"; exit 1; fi; }

# The layering contracts of pyproject.toml first (the student library imports nothing of the grader).
test-fast: $(STAMP) system-deps
	$(RUN) $(BIN)/lint-imports
	$(RUN) $(PYTEST) -m "not slow" -q

# The end-to-end tests alone, ordered as in make test.
test-slow: $(STAMP) system-deps
	$(RUN) $(PYTEST) -m "slow and not catalogue" --dist worksteal -v --durations=12

# The catalogue entries make test leaves out (P2's nine that train their own policy, 35 to 50 s each on 2 cores
# at a 43 ms training step, two at a time; P3's, about a minute each) end to end, and the answered P1's Validate and
# P2 in the browser (each runs its lesson twice):
# after changing a check, a pass mark or the training the grader runs.
test-catalogue: $(STAMP) system-deps
	$(RUN) $(PYTEST) -m catalogue -q --durations=12

bench: $(STAMP)
	$(RUN) $(BIN)/python -m benchmarks.bench_env

bench-train: $(STAMP)
	$(RUN) $(BIN)/python -m benchmarks.bench_policies

bench-marks: $(STAMP)
	$(RUN) $(BIN)/python -m benchmarks.bench_pass_marks

# Problem 3's setting: how few demonstrations BC needs here, and DAgger beside BC per label.
bench-dagger: $(STAMP)
	$(RUN) $(BIN)/python -m benchmarks.bench_dagger

# One student's round against the standalone grader; `make bench-grade BASELINE=REV` measures the kit at
# git revision REV beside it.
bench-grade: $(STAMP) sandbox-deps
	$(RUN) $(BIN)/python -m benchmarks.bench_grading $(if $(BASELINE),--baseline $(BASELINE))

bench-class: $(STAMP) system-deps
	$(RUN) $(BIN)/python -m benchmarks.bench_class

# Training and evaluation over 1, 2 and 4 torch threads, alone and beside a busy core.
bench-threads: $(STAMP)
	$(RUN) $(BIN)/python -m benchmarks.bench_threads --full

bench-bundle: $(STAMP)
	$(RUN) $(BIN)/python -m benchmarks.bench_bundle

# How long make demo takes, step by step (its commands as `make -n demo` prints them).
bench-demo: $(STAMP) sandbox-deps
	$(RUN) $(BIN)/python -m benchmarks.bench_demo

# run_autograder on the answer key as Gradescope runs it, on 2 CPUs and on 1 (docs/gradescope.md's settings).
bench-gradescope: $(STAMP) sandbox-deps
	$(RUN) $(BIN)/python -m benchmarks.bench_gradescope

# Where make test's CPU time goes, by kind of process (its pytest session, sampled from /proc: as long as it).
bench-test-cpu: $(STAMP) system-deps
	$(RUN) $(BIN)/python -m benchmarks.bench_test_cpu

clean:
	rm -rf $(VENV) results .pytest_cache demo_class dist
