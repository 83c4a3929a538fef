# The pedopt user guide: `make docs` builds it strictly into site/ (part of `make test`).
site_name: pedopt
site_description: Calibrate multi-body models of the pedestrian leg and thigh against dynamic bending corridors.
docs_dir: docs
theme:
  name: readthedocs
  # the built site reads from disk (site/index.html) as well as from a server
use_directory_urls: false
strict: true
# every problem a strict build can see is a warning, so it fails the build
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            heading_level: 2
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The model: model.md
  - Rigs and studies: rigs-and-studies.md
  - Bring your own data: bring-your-own-data.md
  - Calibrating each specimen: per-specimen.md
  - Optimisation: optimisation.md
  - Injury moments and export: injury-and-export.md
  - Uncertainty: uncertainty.md
  - Striking the calibrated limb: impact.md
  - Validation: validation.md
  - Results of the default runs: results.md
  - Performance: performance.md
  - File formats: file-formats.md
  - Command reference: commands.md
  - Python API: api.md
  - Sources:
      - Literature facts: literature-facts.md
      - Corridor methods: corridor-methods.md
  - Development: development.md
  - Engineering notes:
      - About these notes: notes/index.md
      - Where the time goes: notes/where-the-time-goes.md
      - Input checking: notes/input-checking.md
      - Numerics versions: notes/numerics-versions.md
      - Outside the kernel: notes/outside-the-kernel.md
