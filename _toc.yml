# Table of contents (jupyter-book format). Chapters in lecture order, in five parts.
# The chapters after the introduction are numbered in the navigation, continuing across parts
# (html.use_multitoc_numbering in _config.yml); the introduction is Chapter 0 of the text and
# stays unnumbered, so that "Chapter 5" in the prose is "5." in the sidebar.
format: jb-book
root: intro
parts:
  - chapters:
      - file: book/00-intro
  - caption: "Part I: Black-box search and the score function"
    numbered: true
    chapters:
      - file: book/01-dps
      - file: book/02-score-function
  - caption: "Part II: Policy gradients and their variance"
    numbered: true
    chapters:
      - file: book/03-reinforce
      - file: book/04-baselines
  - caption: "Part III: Critics and advantages"
    numbered: true
    chapters:
      - file: book/05-actor-critic
      - file: book/06-gae
      - file: book/07-reward-shaping
  - caption: "Part IV: Trust regions"
    numbered: true
    chapters:
      - file: book/08-trust-regions
  - caption: "Part V: Pathwise gradients and off-policy learning"
    numbered: true
    chapters:
      - file: book/09-pathwise
      - file: book/10-td3-sac
      - file: book/11-open-problems
  - chapters:
      - file: book/bibliography
