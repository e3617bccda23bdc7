site_name: lerobot-triman
site_description: "Tri-manual imitation learning for LeRobot: DATS retiming of pairwise-teleoperated demonstrations"
docs_dir: docs
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - pymdownx.highlight
  - pymdownx.superfences
# `mkdocs build --strict` turns every warning below into an error (tests/test_docs.py runs it).
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
nav:
  - Overview: index.md
  - Install: install.md
  - Workflow:
      - Robot and CAN setup: robot.md
      - Teleoperation and recording: recording.md
      - Annotation: annotation.md
      - Review: review.md
      - Retiming (lerobot-dats): dats.md
      - "Video: what is exact": video.md
      - Scale-out: scale-out.md
      - Policy (act_siglip2): policy.md
      - Deploying at 50 Hz: deploy.md
  - Simulation:
      - Simulated task suite: sim.md
      - Closed-loop study: closed-loop.md
  - Benchmarks and results: benchmarks.md
  - Development: development.md
