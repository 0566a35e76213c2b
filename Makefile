# Quick start: `make run` and `make test` (each creates .venv when needed).
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP_RUN  := $(VENV)/.installed-run
STAMP_TEST := $(VENV)/.installed-test
STAMP_DOCS := $(VENV)/.installed-docs
OUT    ?= out

.PHONY: run test install clean
.PHONY: docs

$(PY):
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (stsopt needs Python >= 3.11; set PYTHON=...)"; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP_RUN): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e .
	@touch $@

$(STAMP_TEST): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $@ $(STAMP_RUN)

install: $(STAMP_RUN)

run: $(STAMP_RUN)
	$(VENV)/bin/stsopt run --out $(OUT)
	$(VENV)/bin/stsopt simulate $(OUT)/talos_sts_conditional.json $(OUT)/talos_sts_robust.json \
		$(OUT)/talos_sts_functional.json --grid M=100:200:3,h=1:4:3 --out $(OUT)/sim

# two workers (pytest-xdist), one test file each at a time: CI's machine has two cores
test: $(STAMP_TEST)
	$(PY) -m pytest -q -n 2 --dist loadfile

$(STAMP_DOCS): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e '.[docs]'
	@touch $@ $(STAMP_RUN)

# the documentation site (MkDocs + mkdocstrings API reference) into site/; warnings are errors
docs: $(STAMP_DOCS)
	$(PY) -m mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache site
