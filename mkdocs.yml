site_name: torchrl_vaenav
site_description: TorchRL components for vision-guided UAV obstacle avoidance with learned state representations
repo_url: ""
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - What and why: index.md
  - Quickstart: quickstart.md
  - Design: design.md
  - Environment: environment.md
  - Perception and transforms: perception.md
  - Composing transforms: transforms.md
  - Training: training.md
  - Evaluation: evaluation.md
  - Results: results.md
  - Whole-corridor screens: screens.md
  - Whole-corridor recipes, default budget: confirm.md
  - Benchmarks: benchmarks.md
  - Scaling out: scaling.md
  - Flying it (export, Pilot): deploy.md
  - Reliability: reliability.md
  - API reference: api.md
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            merge_init_into_class: true
            show_if_no_docstring: false
            filters: ["!^_"]
validation:
  nav:
    omitted_files: warn
  links:
    not_found: warn
    anchors: warn
