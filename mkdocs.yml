# The documentation site: `make docs` builds it into site/ (mkdocs build --strict).
# Generated parts of the pages (tables from the code and from docs/*.json, the replays) come from
# the hook docs/_hooks/generate.py; the API reference from the docstrings, through mkdocstrings.
site_name: swarm-env
site_description: Kim (2022) 3D robot-swarm formation control as a PettingZoo ParallelEnv and a batched env
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: true

exclude_docs: |
  _hooks/
  comparison.md
  paper_vs_concurrent.md
  robustness.md
  *.csv

theme:
  name: material
  font: false          # no Google Fonts: the site works offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

hooks:
  - docs/_hooks/generate.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
              warnings: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: false
            separate_signature: true

markdown_extensions:
  - admonition
  - tables
  - attr_list
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The model: model.md
  - Observations, actions, state: observations.md
  - Configuration: configuration.md
  - Scenarios: scenarios.md
  - Controllers: controllers.md
  - evaluate.py: evaluate.md
  - Training: training.md
  - Realism (noise, loss, delay): realism.md
  - Vehicle dynamics: dynamics.md
  - Replays, video, frames: replays.md
  - Scale-out on Ray: ray.md
  - Results:
      - Reproducing Section 6: paper-section6.md
      - Comparisons and robustness: results.md
      - Shipped models: models.md
      - Benchmarks: benchmarks.md
  - Code layout: layout.md
  - Changelog: changelog.md
  - API reference: api.md
