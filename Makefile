# Quick start: `make run` and `make test` (each creates .venv when needed).
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP_RUN  := $(VENV)/.installed-run
STAMP_TEST := $(VENV)/.installed-test
STAMP_DOCS := $(VENV)/.installed-docs
OUT    ?= out
# pip without setuptools' editable-install banner (a BuildBackendWarning: "Editable installation. Please
# be careful with folders in your working directory ...") and MkDocs without Material's MkDocs-2 notice
PIP    := PYTHONWARNINGS="ignore:Editable installation" $(PY) -m pip install --quiet
export NO_MKDOCS_2_WARNING := 1

.PHONY: run test install clean
.PHONY: docs

$(PY):
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (stsopt needs Python >= 3.11; set PYTHON=...)"; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP_RUN): pyproject.toml | $(PY)
	@echo "$(PY) -m pip install -e ."
	@$(PIP) -e .
	@touch $@

$(STAMP_TEST): pyproject.toml | $(PY)
	@echo "$(PY) -m pip install -e '.[test]'"
	@$(PIP) -e '.[test]'
	@touch $@ $(STAMP_RUN)

install: $(STAMP_RUN)

# the four variants compared into $(OUT)/report.md, then a 3 x 3 MuJoCo grid into $(OUT)/sim (linked from it)
run: $(STAMP_RUN)
	$(VENV)/bin/stsopt run --out $(OUT)

# two workers (pytest-xdist), one test file each at a time: CI's machine has two cores
test: $(STAMP_TEST)
	$(PY) -m pytest -q -n 2 --dist loadfile

$(STAMP_DOCS): pyproject.toml | $(PY)
	@echo "$(PY) -m pip install -e '.[docs]'"
	@$(PIP) -e '.[docs]'
	@touch $@ $(STAMP_RUN)

# the documentation site (MkDocs + mkdocstrings API reference) into site/; warnings are errors
docs: $(STAMP_DOCS)
	$(PY) -m mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache site
