# CaDM: one entangled context at the input, a single head, no InfoNCE.
defaults:
  - _base
  - _self_

preset: cadm
