# The documentation site: `mkdocs build --strict` (CI builds it; a broken link or API
# reference fails the build). `mkdocs serve` to read it while writing.
site_name: qprender
site_description: Force and pose rendering on underactuated hand exoskeletons
docs_dir: docs
site_dir: site
exclude_docs: |
  hooks/
strict: true
theme:
  name: material
  font: false  # the reader's system fonts: nothing fetched from the internet
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.arithmatex:  # typeset as MathML by docs/hooks/mathml.py: no script, no CDN
      generic: true
hooks:
  - docs/hooks/mathml.py
  - docs/hooks/cli_reference.py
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
            show_root_full_path: false
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Theory: theory.md
  - Guide:
      - Run configuration: configuration.md
      - The qprender command: cli.md
      - Command reference: cli-reference.md
      - Solvers and the guard: solvers.md
      - The simulator: simulator.md
      - The control loop: control-loop.md
      - Logs, Foxglove and the live view: foxglove.md
      - Safety: safety.md
      - CAN protocol and device: can-protocol.md
      - Plugins: plugins.md
  - Results:
      - Benchmarks: benchmarks.md
      - The study: study.md
  - API reference:
      - Rendering core: api/core.md
      - Strategies and constraints: api/strategies.md
      - Solvers: api/solvers.md
      - Devices and kinematics: api/devices.md
      - The control loop: api/control.md
      - One call, configuration, registries, logs, live view: api/application.md
  - Changelog: changelog.md
