# The documentation site: `make docs` builds it into site/, `make lint` builds it with
# --strict (a broken link, anchor or API reference fails). The API pages are generated from
# the docstrings by mkdocstrings (numpy style).
site_name: qdlib
site_description: Gate voltages that make a gated quantum-dot array simulate a chosen Hubbard model
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    scheme: default

# A link to a missing page or anchor is a warning, and --strict makes every warning an error.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

# Checks that docs/api/ has a block for every qdlib module (a missing one fails --strict).
hooks:
  - tools/mkdocs_hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - tools/griffe_sphinx_roles.py:SphinxRoles
            docstring_style: numpy
            show_source: false
            show_root_heading: false
            show_root_toc_entry: false
            heading_level: 3
            members_order: source
            show_signature_annotations: false
            separate_signature: true
            filters: ["!^_[^_]"]
            show_if_no_docstring: false
            merge_init_into_class: true

nav:
  - Home: index.md
  - Guide:
      - The pipeline: pipeline.md
      - Configuration: configuration.md
      - Tuning (Bayesian optimisation): tuning.md
      - Rerun, resume, scale out: scaling.md
      - Known limitations: limitations.md
      - Measurements and benchmarks: benchmarks.md
      - Development: development.md
  - Design notes: design.md
  - Poisson solver: poisson_solver.md
  - Results: results.md
  - API:
      - Layouts: api/layouts.md
      - Electrostatics: api/electrostatics.md
      - States: api/states.md
      - Hubbard: api/hubbard.md
      - Tables: api/tables.md
      - Tuning: api/tuning.md
      - Plots: api/plots.md
      - Report: api/report.md
      - Top-level modules: api/toplevel.md
