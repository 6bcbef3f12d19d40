# One venv, created on first use; every target runs through it.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
PYTHON := $(BIN)/python
STAMP := $(VENV)/.installed

.PHONY: venv codegen test lint verify fit identify tune realism report report-c bench campaign fuzz fmu float target pil misra publish \
	docs clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

# Every target but codegen and publish writes its reports into report/<target>/ (git-ignored, like build/).

## codegen: the main job (generates, compiles and summarises the C controller); writes generated/ and
## docs/codegen_report.md/.html (deterministic, committed)
codegen: venv
	$(PYTHON) -m harness.design_cli verify
	$(PYTHON) -m codegen
	$(PYTHON) -m harness.codegen_report

## test: the whole test suite
test: venv
	$(PYTHON) -m pytest -q

# docs reads docs/ and writes only build/docs/ (HTML and doctrees). Its paths are variables: tests/test_docs_current.py
# fails on a recipe that names docs/, where only codegen and publish may write.
SPHINX_SRC := docs
SPHINX_OUT := build/docs
## docs: the user guide and API reference (Sphinx, MyST, numpydoc) into build/docs/; any warning fails
docs: venv
	$(BIN)/sphinx-build -W --keep-going -b html $(SPHINX_SRC) $(SPHINX_OUT)

lint: venv
	$(BIN)/ruff check design codegen harness tests

verify: venv
	$(PYTHON) -m harness.design_cli verify

## fit: the valve's polynomial fit into design/actuator.toml's FIT block; its plot into report/fit/
fit: venv
	$(PYTHON) -m harness.design_cli fit --plot report/fit/valve_fit.png

## identify: the friction identification on the simulated bench (the excitation, its log with a known truth friction,
## the fit and its friction-velocity map) into report/identify/; on a bench: `python -m harness.identify friction LOG.csv`
identify: venv
	$(PYTHON) -m harness.identify reference --out report/identify/reference.csv
	$(PYTHON) -m harness.identify simulate-log --reference report/identify/reference.csv --out report/identify/log.csv
	$(PYTHON) -m harness.identify friction report/identify/log.csv --plot report/identify/friction.png

## tune: differential evolution of Q (w), k1, k2 and the ESO's q_w over the realism suite on the compiled closed loop
## (~4 min on 2 cores); writes report/tune/ (add --write by hand)
tune: venv
	$(PYTHON) -m harness.tune --out report/tune

## realism: the realism suite (friction, supply, valve gain, mass, offsets, noise and delay) for both controllers
## on the fast simulator, into report/realism/
realism: venv
	$(PYTHON) -m harness.realism --out report/realism

## report: the paper's experiments on bench and ideal sensors (figures, metrics, gain study) and the bench-sensor
## acceptance targets, symbolic controller, into report/experiments/; report-c runs the compiled one into report/c
report: venv
	mkdir -p report/experiments/figures
	$(PYTHON) -m harness.experiments --out report/experiments --sensors bench
	$(PYTHON) -m harness.experiments --out report/experiments --sensors ideal
	$(PYTHON) -m harness.experiments --out report/experiments --acceptance --duration 10

report-c: venv codegen
	$(PYTHON) -m harness.experiments --out report/c --controller c

## bench: the C step next to a minimal generated step of the law, ctypes, CasADi; the closed-loop simulators
## side by side (fast, plain C loop, CVODES, scipy);
## into report/bench/
bench: venv
	$(PYTHON) -m harness.bench_controller --out report/bench/bench_controller.txt
	$(PYTHON) -m harness.bench_sim --report report/bench/bench_sim.txt

## campaign: a 40-run Monte-Carlo campaign on the fast simulator, into report/campaign/
campaign: venv
	$(PYTHON) -m harness.campaign --n 40 --seed 1 --out report/campaign

## fuzz: >= 100,000 generated inputs through the C step, normal and ASan+UBSan builds; then the libFuzzer harness
## (clang, ASan+UBSan) for >= 1e7 steps of both controllers, corpus, crashes and logs in build/fuzz/; fails on any
## finding (FUZZ_STATE_FINITE=0 drops the rule "no FAULT bit => finite state")
fuzz: venv
	$(PYTHON) -m pytest -q tests/test_fuzz.py
	$(PYTHON) tests/fuzz/run_libfuzzer.py --steps 1e7 --state-finite $(or $(FUZZ_STATE_FINITE),1)

## target: Cortex-M4F cross-build (double and float): code size and worst-case stack of the step (report/target/)
target: venv
	$(PYTHON) -m codegen.target --out report/target/target_report.md

## pil: processor-in-the-loop on QEMU's Cortex-M4F (mps2-an386): lockstep with the host, closed loop, instructions/step
## (report/pil/)
pil: venv
	$(PYTHON) -m harness.pil --out report/pil/pil_report.md

## fmu: FMI 2.0 co-simulation FMU of the proposed controller (build/pt3sm.fmu), validated by FMPy
fmu: venv
	$(PYTHON) -m codegen.fmu
	$(PYTHON) -m fmpy.cli validate build/pt3sm.fmu

## float: single-precision build (build/float/) and its closed-loop accuracy against double
float: venv
	$(PYTHON) -m harness.precision

## misra: cppcheck's MISRA C:2012 addon on the generated sources (report/misra/)
misra: venv
	$(PYTHON) -m codegen.misra --out report/misra/misra_report.md

## publish: publishes into docs/: regenerates every committed report there (codegen.publish.PUBLISHED: tune.md,
## realism.md, identify_acceptance.md, metrics_{bench,ideal}.{md,csv}, gains.md, acceptance.md, campaign_summary.md, misra_report.md, pil_report.md,
## target_report.md, bench_controller.txt, bench_sim.txt, codegen_report.md/.html, figures/*.png), each stamped
## with the inputs it was made from; tests/test_docs_current.py checks the stamps. Slow (every study, in full).
## Order: pil before target and the benches before codegen_report, which include their figures.
publish: codegen
	mkdir -p docs/figures build/publish
	cp design/actuator.toml build/publish/actuator.toml
	$(PYTHON) -m harness.design_cli --params build/publish/actuator.toml fit --plot docs/figures/valve_fit.png
	$(PYTHON) -m harness.tune --out docs
	$(PYTHON) -m harness.realism --out docs
	$(PYTHON) -m harness.identify acceptance --out docs
	$(PYTHON) -m harness.experiments --out docs --sensors bench
	$(PYTHON) -m harness.experiments --out docs --sensors ideal
	$(PYTHON) -m harness.experiments --out docs --acceptance --duration 10
	rm -rf build/publish/campaign
	$(PYTHON) -m harness.campaign --n 1000 --seed 0 --friction none --out build/publish/campaign --publish docs
	$(PYTHON) -m codegen.misra --out docs/misra_report.md
	$(PYTHON) -m harness.pil --out docs/pil_report.md
	$(PYTHON) -m codegen.target --out docs/target_report.md
	$(PYTHON) -m harness.bench_controller --out docs/bench_controller.txt
	$(PYTHON) -m harness.bench_sim --report docs/bench_sim.txt
	$(PYTHON) -m harness.codegen_report
	$(PYTHON) -m pytest -q tests/test_docs_current.py

clean:
	rm -rf build report
