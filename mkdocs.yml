# The documentation site: `make docs` builds docs/ into out/site/ with --strict (any warning fails:
# a broken link or anchor, a page left out of the nav). `make test` runs it.
site_name: mooring-stack
site_description: "Autonomous mooring — lidar bollard detection (3DFM, MFCM), ABB arm kinematics, jerk-limited rope placement, the ABB controller over EGM"
docs_dir: docs
site_dir: out/site
use_directory_urls: false  # plain .html files: the site opens from the disk without a server

theme:
  name: material
  font: false  # no web fonts: the site builds and reads offline
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition

validation:
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn

nav:
  - Overview: index.md
  - The main command: plan.md
  - Perception: perception.md
  - The Ouster sensor: sensor.md
  - The occupied bollard: occupied.md
  - Speed: performance.md
  - Robot and kinematics: robot.md
  - Planning: planning.md
  - Controller: controller.md
  - Closed loop: closed-loop.md
  - Seas, the arm's lag, search: sea.md
  - Evaluation and studies: evaluation.md
  - Configuration: configuration.md
  - Data: data.md
  - Tests and hardening: development.md
  - Known limits: limits.md
