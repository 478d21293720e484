# The documentation site. Build (warnings are errors, every internal link and anchor checked):
#     mkdocs build --strict -d site
# The pages' code blocks are executed by tests/test_docs.py.
site_name: diffsim
site_description: A differential-drive robot simulator with a Rust core, as Gymnasium environments
docs_dir: docs
site_dir: site
strict: true
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

theme:
  name: material
  font: false # no fonts fetched from the network: the site works offline
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - search.highlight
    - toc.follow

# Generated parts of pages (the CLI's help, the environments' spaces, the bundled problems
# and models) come from the installed package, so that they cannot drift from it.
hooks:
  - scripts/docs_hooks.py

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            heading_level: 2
            filters: ["!^_"]

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

nav:
  - Home: index.md
  - Install: install.md
  - Quickstart: quickstart.md
  - Environments:
      - environments/index.md
      - DiffDriveWheels-v0: environments/wheels.md
      - DiffDriveGains-v0: environments/gains.md
      - Vector environments: environments/vector.md
  - Problems: problems.md
  - Controllers: controllers.md
  - Training and evaluation: training.md
  - Gain tuning: tuning.md
  - Identification and design: identification.md
  - Active learning: active.md
  - A real robot (plant): plant.md
  - Deploy on a robot: deploy.md
  - Other RL libraries: libraries.md
  - Limits and bad input: limits.md
  - Reference:
      - Command line: cli.md
      - Python API: api.md
      - Rust crate: rust.md
  - Benchmarks and results:
      - results/index.md
      - Benchmarks (2026-12-14): results/2026-12-14-benchmarks.md
      - Vector environment (2026-12-18): benchmarks/vector.md
      - Identification and design (2026-12-14): results/2026-12-14-identification.md
      - Training (2026-12-18): results/2026-12-18-training.md
      - MPC (2026-12-18): results/2026-12-18-mpc.md
      - Gain tuning (2026-12-18): results/2026-12-18-tuning.md
      - Active learning (2026-12-18): results/2026-12-18-active.md
      - Model check (2026-12-22): results/2026-12-22-model-check.md
      - MPC at its best (2026-12-22): results/2026-12-22-mpc-at-its-best.md
  - Development: development.md
  - Changelog: changelog.md
