site_name: swq-gym
site_description: A Gymnasium suite for DoS attack and defence studies on networked switched systems with quantized feedback
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - pymdownx.details
  - pymdownx.superfences
  - tables
  - toc:
      permalink: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]

nav:
  - Home: index.md
  - Guides:
      - Simulation: guide/simulation.md
      - Environments: guide/envs.md
      - Engines: guide/engines.md
      - Attacks and the falsifier: guide/attacks.md
      - Theorem checks and design: guide/design.md
      - Training: guide/training.md
      - Robustness: guide/robustness.md
      - Command line: guide/cli.md
      - Trace files: guide/trace.md
      - Strategy plug-ins: plugins.md
  - Architecture: architecture.md
  - Performance: performance.md
  - Testing: testing.md
  - Paper mapping: paper-mapping.md
  - Hyperparameters: hyperparams.md
  - Generated reports:
      - Reproduction: reproduction.md
      - Design synthesis: design.md
      - Falsification: falsification.md
      - The yardstick against everything else: yardstick.md
      - The bracket (bound and best attack): bracket.md
      - "Baselines: can learning reach the worst case?": baselines.md
      - Invariants: invariants.md
      - Robustness: robustness.md
      - Robustness, per level: robustness-levels.md
      - Defender study: defender.md
      - Fidelity archive: fidelity.md
  - API reference:
      - Systems and model: api/model.md
      - Simulation loop: api/loop.md
      - Engines: api/engines.md
      - Environments: api/envs.md
      - Adversary: api/adversary.md
      - Analysis: api/analysis.md
      - Agents: api/agents.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
