# The documentation site: `mkdocs build --strict` (warnings fail); output in site/ (git-ignored).
# Install with `pip install -e ".[docs]"`. docs/hooks.py runs the tutorials and writes the CLI
# reference while the site builds, so their figures, outputs and option tables cannot drift.
site_name: proxops
site_description: A batched virtual testbed for spacecraft rendezvous, proximity operations and docking control
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: true
exclude_docs: |
  hooks.py

theme:
  name: material
  font: false            # no web fonts: the site works offline
  features:
    - navigation.sections
    - navigation.indexes   # a section's index page is its link (Tutorials, Reference)
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo

hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_if_no_docstring: false   # tests/test_docs.py checks that every public name has a docstring
            members_order: source
            heading_level: 2
            filters: ["!^_"]
            separate_signature: true
            show_signature_annotations: false
            merge_init_into_class: true

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [".", "examples"]
      check_paths: true
      dedent_subsections: true

validation:
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The model: model.md
  - Guides:
      - The engine: engine.md
      - Adding a component: components.md
      - Controllers: controllers.md
      - Navigation: navigation.md
      - Studies: studies.md
      - The results store: results-store.md
      - The report: report.md
      - The camera: camera.md
      - The viewer: viewer.md
  - Tutorials:
      - tutorials/index.md
      - Your controller in a dispersed study: tutorials/controller-study.md
      - A policy through the vector env: tutorials/gym-policy.md
      - Train a docking policy with PPO: tutorials/rl-docking.md
      - A camera trial: tutorials/camera.md
  - Benchmarks: benchmarks.md
  - Reference:
      - reference/index.md
      - Command line: reference/cli.md
      - Simulation: reference/sim.md
      - Models: reference/models.md
      - CW model: reference/cw.md
      - Records: reference/records.md
      - Controllers: reference/controllers.md
      - Sensors: reference/sensors.md
      - Estimators: reference/estimators.md
      - Study specs: reference/spec.md
      - Results store: reference/store.md
      - Gymnasium: reference/gym.md
      - Model parameters: reference/params.md
      - Target model: reference/target.md
