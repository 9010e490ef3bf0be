# The documentation site: `mkdocs serve` to read it locally, `mkdocs build --strict` to build it
# (tests/test_docs.py does, so a broken link or a missing reference fails the tests).
# The reference pages docs/reference/{cli,config,layouts}.md are generated: python docs/gen_reference.py
site_name: swarmwall
site_description: Ant-inspired walling between robot swarms - a fast, reproducible simulator
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: light mode}
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc: {permalink: true}
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets: {base_path: ["."], check_paths: true}
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
not_in_nav: |
  /results/**
exclude_docs: |
  gen_reference.py
  tutorials/*.py
nav:
  - Home: index.md
  - Get started: get-started.md
  - Tutorials:
      - Compare controllers on a layout: tutorials/compare-controllers.md
      - Sweep a parameter and read the plot: tutorials/sweep.md
      - Train a policy with several seeds and evaluate it: tutorials/train-and-evaluate.md
      - Walling while foraging: tutorials/foraging.md
      - Use the env from SB3 and TorchRL: tutorials/rl-libraries.md
  - How-to:
      - Run on a Ray cluster: how-to/ray-cluster.md
      - Resume and verify a run: how-to/resume-and-verify.md
      - Export a policy to a robot: how-to/export-to-robot.md
  - Reference:
      - Command line: reference/cli.md
      - Configuration: reference/config.md
      - Layouts: reference/layouts.md
      - Python API: reference/api.md
  - Explanations:
      - The model: model.md
      - Architecture: architecture.md
      - The reproduction: reproduction.md
      - The RL-FSM hybrid: rl.md
      - The policy's arithmetic: rl-arithmetic.md
      - The RL seed and reward study: rl-study.md
      - Calibrating what the paper leaves out: calibration.md
      - Calibration, later stages: calibration-stages.md
      - The claims read more than one way: calibration-readings.md
      - A nestmate-seeking mode set: seek-modes.md
      - The seeking mode set at full length: seek-modes-long.md
      - Walling as a MARL benchmark: marl-benchmark.md
      - Baseline controllers: baselines.md
      - Walling while working: tasks.md
      - Obstacles: obstacles.md
      - Robustness: robustness.md
      - Environments: env.md
      - The robot side: deploy.md
      - The viewer: viewer.md
      - Reliability: reliability.md
  - Benchmarks: benchmarks.md
  - Published results: results/paper/report.md
  - Changelog: changelog.md
  - Archive:
      - Benchmarks history: archive/benchmarks-history.md
      - RL history: archive/rl-history.md
