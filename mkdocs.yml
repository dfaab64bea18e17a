# The manual: `make docs` builds it into site/ (mkdocs build --strict). The pages are docs/*.md.
site_name: viewsel
site_description: Viewpoint selection for supervising robots that watch a construction robot pick and place building elements
docs_dir: docs
site_dir: site
# no repo_url: the site links to nothing outside the repository

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - toc.follow
    - content.code.copy
    - search.highlight

plugins:
  - search

markdown_extensions:
  - tables
  - attr_list
  - md_in_html
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.highlight:
      use_pygments: true
  # protects the LaTeX of method.md from Markdown; shown as written (no MathJax is loaded)
  - pymdownx.arithmatex:
      generic: true

# Broken links, missing anchors and pages left out of the nav are warnings; `--strict` makes them errors.
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Using viewsel: usage.md
  - Run folders: outputs.md
  - BIM input: bim.md
  - Robots in a run: robot-setup.md
  - Adapting to workers and obstacles: adapt.md
  - Choices where the paper leaves one open: choices.md
  - Results: results.md
  - Reliability: reliability.md
  - Dependencies: dependencies.md
  - Tests and benchmarks: testing.md
  - Architecture: architecture.md
  - Reference:
      - How viewsel implements the paper: method.md
      - Run folder formats: formats.md
      - Robot and sensor facts: robots.md
      - Experiments (generated): experiments/experiments.md
