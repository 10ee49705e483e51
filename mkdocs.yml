# The manual: `make docs` builds it into site/ (mkdocs build --strict), `mkdocs serve` serves it.
site_name: howwhy
site_description: Causal learning and explanation from physical, interactive and communicative environments
repo_url: https://github.com/howwhy/howwhy
docs_dir: docs
site_dir: site
strict: true
hooks: [docs/hooks.py]
exclude_docs: hooks.py

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [build/docs]  # made by docs/hooks.py
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - "Chapter 2: grammars and parsers": grammar.md
      - "Chapter 2: the bottle-opening robot": bottle.md
      - "Chapter 2: explanations and the trust study": trust.md
      - "Chapter 3: the OpenLock environment": openlock.md
      - "Chapter 3: the causal learner": causal.md
      - "Chapter 3: reinforcement-learning baselines": rl.md
      - "Chapter 4: scouts and explanations": scout.md
  - Running a study with people: people.md
  - Scaling out on Ray: ray.md
  - Results: results.md
  - Design: design.md
  - API reference:
      - api/grammar.md
      - api/haptic.md
      - api/openlock.md
      - api/causal.md
      - api/rl.md
      - api/scout.md
      - api/mcmc.md
      - api/run.md
