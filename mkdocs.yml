site_name: neuroplan
site_description: A command-line batch experiment runner for receding-horizon trajectory planning
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guide:
      - Concepts: guide/concepts.md
      - Terrains and maps: guide/terrains.md
      - Experiments, sweeps and Dask: guide/experiments.md
      - Plugins: guide/plugins.md
      - The plant and robustness sweeps: guide/plant.md
      - Comparing planners: guide/compare.md
      - The bench: guide/bench.md
      - Design notes and deviations from SPEC: guide/design.md
  - Reference:
      - Commands: reference/commands.md
      - Configuration: reference/configuration.md
      - The run folder: reference/run-folder.md
      - Metrics: reference/metrics.md
      - plans.npz: reference/plans-npz.md
      - Results store and SQLite schema: results-store.md
      - Exit codes: reference/exit-codes.md
      - Code layout: reference/layout.md
  - API:
      - Plugin API (neuroplan.api): api/plugin-api.md
      - Closed-loop runner: api/runner.md
      - Solver results: api/solvers.md
      - Plugin registry: api/registry.md
      - Conformance battery: api/testing.md
  - History: history.md
