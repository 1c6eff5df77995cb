# The manual: docs/*.md as a static site. `mkdocs build --strict` (tests/test_docs.py runs it) turns
# a broken link, a missing anchor or a page left out of `nav` into an error.
site_name: beadflow
site_description: Flow through soft porous media in rigid and elastic sleeves - the manual
docs_dir: docs
site_dir: site                      # git-ignored
theme:
  name: mkdocs
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Contents: index.md
  - The model and its solver: solver.md
  - Constitutive laws: laws.md
  - The edge of existence: existence.md
  - The time-dependent model: transient.md
  - The data contract: data-contract.md
  - "Lab runs: ingest and simulate": lab.md
  - Fit and predict: fit.md
  - The pipeline and the report: pipeline.md
  - "The lab path from Python": python.md
  - "Files, safety and caching": safety.md
  - Regime maps, curves and figures: maps.md
  - "The power-law family: maps over the exponents": laws-gallery.md
  - Figure gallery: figures/README.md
  - Development: development.md
  - Architecture: architecture.md
