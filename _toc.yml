# Table of contents (jupyter-book format). Chapters in lecture order.
format: jb-book
root: intro
chapters:
  - file: book/00-intro
  - file: book/01-dps
  - file: book/02-score-function
  - file: book/03-reinforce
  - file: book/04-baselines
  - file: book/05-actor-critic
  - file: book/06-gae
  - file: book/07-reward-shaping
  - file: book/08-trust-regions
  - file: book/bibliography
