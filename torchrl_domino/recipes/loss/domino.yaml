# DOMINO: one context per confounder, decomposed InfoNCE (Eq. 6), multiple-choice heads.
defaults:
  - _base
  - _self_

preset: domino
