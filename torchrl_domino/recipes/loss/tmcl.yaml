# T-MCL: one entangled context at the heads, multiple-choice heads, no InfoNCE.
defaults:
  - _base
  - _self_

preset: tmcl
