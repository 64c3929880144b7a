# The documentation site: `ringmpc docs` builds it into site/ (warnings are errors).
# MkDocs with Material: the pages stay the plain Markdown files in docs/ that GitHub shows too.
site_name: ringmpc
site_description: Decentralized MPC for re-spacing a satellite ring, every spacecraft its own process
docs_dir: docs
site_dir: site
use_directory_urls: false  # the built site opens from the disk as well as from a server
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - search.highlight
    - content.code.copy
# docs/API_REFERENCE.md: the Python API from its docstrings (mkdocstrings, griffe reads the
# source: `paths` is the repository root, where ringmpc/ links the top-level folders in)
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null  # plain prose: no Args:/Returns: sections to parse
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_labels: false
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            merge_init_into_class: true  # a dataclass's fields show as its signature
            show_if_no_docstring: true
            filters: ["!^_"]
            members_order: source
            heading_level: 3
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Tutorial: TUTORIAL.md
  - How-to guides:
      - Fly a ring (run and swarm): USAGE.md
      - Watch a run in the Rerun viewer: VIEWER.md
      - Write a scenario file: SCENARIO_FILES.md
      - Choose a controller by p: CHOOSING.md
      - Fly under lossy links: LOSSY_LINKS.md
      - Inject faults: FAULTS.md
      - Hosts, containers, secure runs: DEPLOY.md
      - Fly a Walker shell across hosts: SHELL_HOSTS.md
      - Run a sweep on a Dask cluster: DASK_SWEEP.md
      - Add your own controller: CONTROLLERS.md
      - Use it from Python: PYTHON_API.md
  - Reference:
      - Command line: CLI.md
      - Python API: API_REFERENCE.md
      - Scenario file: SCENARIO.md
      - Run results (result.json, traces.csv): RESULTS.md
      - Wire protocol: PROTOCOL.md
      - Dependencies: DEPENDENCIES.md
      - Benchmarks: BENCHMARKS.md
  - Explanation:
      - The model and the controllers: MODEL.md
      - Architecture: ARCHITECTURE.md
      - "Study: reproducing the paper": REPRODUCTION.md
      - "Study: calibration": CALIBRATION.md
      - "Study: lossy links": LINKS.md
      - "Study: links from geometry": LINK_GEOMETRY.md
      - "Study: cooperative MPC": COOPERATIVE.md
      - "Study: fidelity and inclined rings": FIDELITY.md
      - "Study: scaling": SCALING.md
      - "Study: performance": PERFORMANCE.md
      - How the screenshots were taken: SCREENSHOT.md
