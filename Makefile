# Two commands do all the set-up on a fresh machine:
#   make run    the default workflow (config/config.yaml), then report.html
#   make test   the whole test suite
# and `make baselines` adds the comparison studies (TPE, random search) to a run's results.
# Both create .venv when missing and install qdlib into it (versions from requirements.lock);
# make test adds the `slurm` extra (Snakemake's SLURM executor, for tests/test_slurm.py) and
# the `postgres` one (the PostgreSQL driver, for tests/test_shared_storage.py); make lint and
# make docs add the `docs` one (mkdocs, mkdocs-material, mkdocstrings).
# `make lint` checks the code, the workflow and the documentation site (mkdocs build --strict:
# a broken link, anchor or API reference fails); `make docs` builds that site into site/.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
EXTRAS_STAMP := $(VENV)/.installed-extras
DOCS_STAMP := $(VENV)/.installed-docs
# mkdocs-material prints a notice about MkDocs 2.0 on every build unless this is set.
MKDOCS := NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs
CORES ?= 2
CONFIG ?=
CONFIG_ARGS := $(if $(CONFIG),--configfile $(CONFIG),)
BASELINE_ARGS := --configfile $(if $(CONFIG),$(CONFIG) ,)config/baselines.yaml

.PHONY: run baselines test lint docs bench report clean-venv

$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c requirements.lock -e '.[test]'
	touch $(STAMP)

$(EXTRAS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -c requirements.lock -e '.[test,slurm,postgres]'
	touch $(EXTRAS_STAMP)

$(DOCS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -c requirements.lock -e '.[test,docs]'
	touch $(DOCS_STAMP)

run: $(STAMP)
	$(BIN)/snakemake --cores $(CORES) $(CONFIG_ARGS)
	$(BIN)/snakemake --report report.html $(CONFIG_ARGS)

# The run's config with config/baselines.yaml laid over it: the same results folder, plus
# the studies marked `baseline: true`; the BO table, samplers.png and report then show them.
baselines: $(STAMP)
	$(BIN)/snakemake --cores $(CORES) $(BASELINE_ARGS)
	$(BIN)/snakemake --report report.html $(BASELINE_ARGS)

# The test files on $(CORES) workers (tests/conftest.py: the longest first); a file's tests
# stay on one worker. `.venv/bin/python -m pytest tests/FILE.py` runs one file serially.
test: $(EXTRAS_STAMP)
	$(BIN)/python -m pytest -n $(CORES) --dist loadfile

lint: $(DOCS_STAMP)
	$(BIN)/ruff check .
	$(BIN)/snakefmt --check Snakefile workflow/rules
	$(BIN)/snakemake --lint
	$(MKDOCS) build --strict --site-dir site

# The documentation site (mkdocs.yml): README's guide in docs/, the design notes, the results
# page and the API from the docstrings, into site/.
docs: $(DOCS_STAMP)
	$(MKDOCS) build --strict --site-dir site

report: $(STAMP)
	$(BIN)/snakemake --report report.html $(CONFIG_ARGS)

bench: $(STAMP)
	$(BIN)/python benchmarks/poisson.py

clean-venv:
	rm -rf $(VENV)
