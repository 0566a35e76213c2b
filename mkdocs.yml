# Documentation site: `make docs` builds it into site/ (mkdocs build --strict).
site_name: stsopt
site_description: Joint-space reference manifolds for humanoid robots that physically assist people.
docs_dir: docs
site_dir: site
use_directory_urls: false   # site/*.html mirror docs/*.md, so the relative links of the pages work
theme:
  name: material            # Material for MkDocs (the mkdocs-material package of the docs extra)
  features:
    - content.code.copy     # a copy button on every code block
    - navigation.sections
    - navigation.top
    - search.highlight
    - search.suggest
    - toc.follow
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: light mode}

strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - pymdownx.highlight:
      anchor_linenums: false
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 1

nav:
  - Home: index.md
  - Method: method.md
  - Problem files: problem.md
  - Scripting: scripting.md
  - Tutorial: tutorial.md
  - Metrics: metrics.md
  - Benchmark: bench.md
  - Export to C: export.md
  - Deploying with ROS 2: deploy.md
  - Physics check in MuJoCo (and PyBullet): simulation.md
  - Viewer and videos: viewer.md
  - Command line: cli.md
  - Bad input and errors: errors.md
  - Reproducing the paper: reproduction.md
  - API reference:
      - stsopt: api/stsopt.md
      - stsopt.problem: api/problem.md
      - stsopt.model: api/model.md
      - stsopt.manifold: api/manifold.md
      - stsopt.nlp: api/nlp.md
      - stsopt.solver: api/solver.md
      - stsopt.analysis: api/analysis.md
      - stsopt.report: api/report.md
      - stsopt.bench: api/bench.md
      - stsopt.export: api/export.md
      - stsopt.sim: api/sim.md
      - stsopt.view: api/view.md
      - stsopt.errors, checks, files, folders, staging, processes: api/errors.md
