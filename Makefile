# One venv, created on first use; every target runs through it.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
PYTHON := $(BIN)/python
STAMP := $(VENV)/.installed

.PHONY: venv codegen test lint verify fit tune report report-c bench campaign fuzz fmu float target pil misra clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

## codegen: the main job (generates, compiles and summarises the C controller)
codegen: venv
	$(PYTHON) -m harness.design_cli verify
	$(PYTHON) -m codegen
	$(PYTHON) -m harness.codegen_report

## test: the whole test suite
test: venv
	$(PYTHON) -m pytest -q

lint: venv
	$(BIN)/ruff check design codegen harness tests

verify: venv
	$(PYTHON) -m harness.design_cli verify

fit: venv
	$(PYTHON) -m harness.design_cli fit

## tune: choose Q (w), k1, k2, rho and the ESO's q_w by closed-loop runs; writes docs/tune.md (add --write by hand)
tune: venv
	$(PYTHON) -m harness.tune

## report: the paper's experiments on bench and ideal sensors (figures, metrics, gain study) and the issue-11
## targets, symbolic controller, into docs/; report-c runs the compiled one into report/c
report: venv
	mkdir -p docs/figures
	$(PYTHON) -m harness.experiments --out docs --sensors bench
	$(PYTHON) -m harness.experiments --out docs --sensors ideal
	$(PYTHON) -m harness.experiments --out docs --acceptance --duration 10

report-c: venv codegen
	$(PYTHON) -m harness.experiments --out report/c --controller c

## bench: the C step next to a minimal generated step of the law, ctypes, CasADi; the closed-loop simulators
## side by side (fast, plain C loop, CVODES, scipy) and the fast simulator against commit 0380609 (needs git)
bench: venv
	mkdir -p docs
	$(PYTHON) -m harness.bench_controller | tee docs/bench_controller.txt
	$(PYTHON) -m harness.bench_sim --baseline 0380609 | tee docs/bench_sim.txt

campaign: venv
	$(PYTHON) -m harness.campaign --n 40 --seed 1 --out report/campaign

## fuzz: >= 100,000 generated inputs through the C step, normal and ASan+UBSan builds (build/fuzz/)
fuzz: venv
	$(PYTHON) -m pytest -q tests/test_fuzz.py

## target: Cortex-M4F cross-build (double and float): code size and worst-case stack of the step
target: venv
	$(PYTHON) -m codegen.target

## pil: processor-in-the-loop on QEMU's Cortex-M4F (mps2-an386): lockstep with the host, closed loop, instructions/step
pil: venv
	$(PYTHON) -m harness.pil

## fmu: FMI 2.0 co-simulation FMU of the proposed controller (build/pt3sm.fmu), validated by FMPy
fmu: venv
	$(PYTHON) -m codegen.fmu
	$(PYTHON) -m fmpy.cli validate build/pt3sm.fmu

## float: single-precision build (build/float/) and its closed-loop accuracy against double
float: venv
	$(PYTHON) -m harness.precision

misra: venv
	$(PYTHON) -m codegen.misra

clean:
	rm -rf build report
