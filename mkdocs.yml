site_name: ndob
site_description: A virtual force/torque sensor for robot arms from joint encoders and torques
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Results and timings: results.md
  - Real logs: logs.md
  - Calibration: calibration.md
  - Collision detection: detection.md
  - URDF, replay and MuJoCo: urdf-replay-mujoco.md
  - Many logs (ndob fleet): fleet.md
  - Checks on bad input: errors.md
  - Paper notes: paper-notes.md
  - API reference: api.md
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            heading_level: 3
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            show_if_no_docstring: false
            show_symbol_type_heading: true
            show_symbol_type_toc: true
validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
