site_name: mirage-drake
site_description: MIRAGE shared-control VR teleoperation of a UR5e + Robotiq 2F-85, as Drake Systems
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc: {permalink: true}
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # Google-style "a, b: ..." lines document several parameters at once.
            docstring_options: {warn_unknown_params: false, warn_missing_types: false}
            show_source: false
            show_root_heading: true
            heading_level: 3
            members_order: source
validation:
  links: {not_found: warn, anchors: info, unrecognized_links: info, absolute_links: info}
nav:
  - Home: index.md
  - Install: install.md
  - The first hour: tutorial.md
  - Concepts: concepts.md
  - Building diagrams from Python: python.md
  - The scenario: scenario.md
  - Commands: commands.md
  - The task and its metrics: task.md
  - The paper's definitions beside ours: definitions.md
  - The simulated operator: operator.md
  - Recording and LeRobot export: recording.md
  - MMIPN: mmipn.md
  - The study: study.md
  - The study's analysis: study_analysis.md
  - Browser teleop: browser_teleop.md
  - The headset: headset.md
  - The headset protocol: headset_protocol.md
  - Hardware: hardware.md
  - Physics and models: models.md
  - Testing: testing.md
  - Benchmarks: benchmarks.md
  - Layout and licences: layout.md
  - API reference: api.md
  - Results:
      - results/README.md
