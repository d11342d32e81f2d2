# Documentation site: `pip install -e ".[docs]"`, then `mkdocs serve` (or
# `mkdocs build --strict`, as CI does). The API reference and the example
# pages are generated from the docstrings and examples/ by docs/hooks/fesd_docs.py.
site_name: fesd
site_description: >-
  Finite Elements with Switch Detection: simulation and optimal control of
  Filippov systems
docs_dir: docs
site_dir: site

# The hook is Python, not a page.
exclude_docs: |
  /hooks/

hooks:
  - docs/hooks/fesd_docs.py

theme:
  name: material
  # No web fonts: the site reads the same offline.
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode

markdown_extensions:
  - toc:
      permalink: true
  - attr_list
  - admonition
  - tables
  - pymdownx.highlight
  - pymdownx.superfences

# With --strict every one of these is an error: no page outside the
# navigation, no link or anchor to nowhere.
validation:
  omitted_files: warn
  not_found: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Models: guide/model.md
      - Reformulations: guide/reformulations.md
      - Simulation: guide/simulate.md
      - Optimal control: guide/ocp.md
      - MPCC solvers: guide/mpcc.md
      - Impacts and friction (time-freezing): guide/contact.md
      - Exits from sliding modes: sliding-exits.md
  - The lecture's experiments: lecture.md
  - Architecture: architecture.md
  - Examples:
      - examples/index.md
      - examples/friction_block_simulation.md
      - examples/friction_block_ocp.md
      - examples/stewart_anitescu.md
      - examples/sliding_mode_ocp.md
      - examples/sliding_mode_mpc.md
      - examples/irma.md
      - examples/bouncing_ball.md
      - examples/landing_with_friction.md
      - examples/push_box_ocp.md
      - examples/ball_bounce_ocp.md
  - API reference:
      - api/fesd.md
      - api/fesd.model.md
      - api/fesd.simulation.md
      - api/fesd.optimal_control.md
      - api/fesd.results.md
      - api/fesd.status.md
      - api/fesd.progress.md
      - api/fesd.mpcc.md
      - api/fesd.discretization.md
      - api/fesd.reformulation.md
      - api/fesd.rk.md
      - api/fesd.plot.md
      - api/fesd.reference.md
      - api/fesd.systems.md
      - api/fesd.gallery.ocp_examples.md
      - api/fesd.simulation.sensitivity.md
      - api/fesd.gallery.lecture.md
      - api/fesd.contact.md
      - api/fesd.contact.reference.md
      - api/fesd.contact.plot.md
  - References: references.md
