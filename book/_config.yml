# Jupyter Book 1.x configuration.
# Notebooks are executed beforehand by scripts/build_book.py (papermill) into
# book/chapters/; the book only renders those executed copies.
title: "edlfunnel: robust entry guidance with sampling-based invariant funnels"
author: "edlfunnel contributors"
only_build_toc_files: true

execute:
  execute_notebooks: "off"

bibtex_bibfiles:
  - references.bib

parse:
  myst_enable_extensions:
    - amsmath
    - colon_fence
    - dollarmath
    - deflist
    - substitution

html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false
  use_download_button: false
  home_page_in_navbar: true

launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  thebe: false

latex:
  latex_documents:
    targetname: edlfunnel.tex

sphinx:
  config:
    html_theme: sphinx_book_theme
    bibtex_reference_style: author_year
    bibtex_default_style: plain
    nb_merge_streams: true
